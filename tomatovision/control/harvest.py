"""One harvesting episode of the hybrid-visual-servo paper: servo to the operation position with a controller
(PBVS, IBVS, HVSC; constant or fuzzy gains), then the cut -- a blind PBVS move that puts the estimated fruit
centre at the stretched-out sleeve's opening (sec. 3.4, step 3) -- and the capture test (:mod:`.sleeve`).

Failures: ``lost`` when the target is not measured for ``lost_frames`` consecutive frames while the controller
needs it, ``timeout`` when the operation position is not reached by ``T_max`` (or the cut move by
``cut_timeout``), ``missed`` when the sleeve does not capture the fruit. For the failure's cause
(:func:`tomatovision.evaluation.control.attribute`) the episode records, against the ground truth: whether a
lost target was truly in view, whether the true errors were inside the tolerances at a timeout while the
estimates were not, the steps a joint spent stopped at its limit, and for a miss the three parts of the final
error (:meth:`HarvestServo.decompose`).
"""
from __future__ import annotations

import numpy as np

from ..conventions import axial_diff_deg, phi_theta_from_axis, wrap_axial_deg
from .episode import Outcome, VisualServo
from .hvsc import HVSC, Single
from .ibvs import HarvestGoal, HarvestIBVS, default_gains, harvest_errors
from .pbvs import PBVS, move_toward, transl
from .perception import fast_measurement
from .sleeve import Sleeve

HARVEST_CONTROLLERS = ("pbvs", "ibvs", "ibvs-fuzzy", "hvsc", "hvsc-fuzzy")


def make_controller(name: str, intrinsics, goal: HarvestGoal, dt: float, *, decouple: bool = True):
    """A harvesting controller by name: pbvs | ibvs | ibvs-fuzzy | hvsc (constant gains) | hvsc-fuzzy."""
    if name not in HARVEST_CONTROLLERS:
        raise ValueError(f"unknown harvesting controller {name!r}; known: {HARVEST_CONTROLLERS}")
    fuzzy = name.endswith("fuzzy")
    ibvs = HarvestIBVS(intrinsics, goal, default_gains(intrinsics, goal.z_d, fuzzy=fuzzy), dt=dt, decouple=decouple)
    if name == "pbvs":
        return Single(PBVS(intrinsics, goal), "pbvs")
    if name.startswith("ibvs"):
        return Single(ibvs, name)
    return HVSC(PBVS(intrinsics, goal), ibvs, name=name)


class HarvestServo(VisualServo):
    """Harvest one target: ``run()`` -> Outcome with final position/angle errors from the capture test."""

    def __init__(self, arm, camera, controller, *, sleeve: Sleeve | None = None, T_max: float = 20.0,
                 cut_timeout: float = 4.0, lost_frames: int = 15, T_cam_error: np.ndarray | None = None,
                 record_truth: bool = False):
        super().__init__(arm, camera, T_max=T_max + cut_timeout, record_truth=record_truth,
                         name=getattr(controller, "name", ""))
        self.controller = controller
        self.sleeve = sleeve or Sleeve()
        self.T_approach = float(T_max)
        self.lost_frames = int(lost_frames)
        self.T_cam_error = np.eye(4) if T_cam_error is None else np.asarray(T_cam_error, float)
        self.phase = "approach"
        self._lost = 0
        self._last = None
        self.T_cut: np.ndarray | None = None
        self.final: dict = {}
        self.detail = ""
        self.limit_steps = 0
        self._first = None  # (measurement, t, true camera pose) of the first estimate with a centre
        self._last_at = None  # the same for the last usable measurement
        self._err = None  # the controller's last errors
        controller.reset()

    def believed_pose(self) -> np.ndarray:
        """The camera pose the controller believes (forward kinematics with the believed hand-eye offset)."""
        return self.arm.camera_pose() @ self.T_cam_error

    def _truth(self, T_true):
        if not self.record_truth:
            return None
        m = self._oracle(T_true)
        return harvest_errors(m, self.controller_goal()) if m.ok else None

    def controller_goal(self) -> HarvestGoal:
        inner = getattr(self.controller, "ibvs", None) or getattr(self.controller, "inner", None)
        return inner.goal

    def step(self) -> str | None:
        T_true = self.arm.camera_pose()
        T_bel = T_true @ self.T_cam_error
        if self.phase == "approach":
            if self.t >= self.T_approach:
                self.detail = "operation position not reached in time"
                self._timeout_truth(T_true)
                return "timeout"
            m = self.camera.observe(T_true)
            if m.ok:
                self._lost, self._last = 0, m
                self._last_at = (m, self.t, T_true)
                if self._first is None and m.center is not None:
                    self._first = self._last_at
            else:
                self._lost += 1
            cmd = self.controller.command(m, T_bel, self.t)
            if cmd.errors is not None:
                self._err = np.asarray(cmd.errors, float)
            feats = np.array([m.u, m.v, m.zc, m.phi_deg, m.theta_deg]) if m.ok else None
            self.record(cmd.mode, cmd.twist, m.ok, feats, cmd.errors, self._truth(T_true))
            if self._lost > self.lost_frames:
                self.detail = f"target lost from view ({m.reason})"
                self.final["in_view"] = self._oracle(T_true).ok
                if not self.final["in_view"]:
                    self.final.update(self._estimate_errors())
                return "lost"
            if cmd.done and self._last is not None and self._last.center is not None:
                self.switch_times.update(self.controller.switch_times)
                self.switch_times["cut"] = self.t
                p = np.asarray(self._last.center, float)
                self.T_cut = T_bel @ transl(p - np.asarray(self.sleeve.offset))
                self.phase = "cut"
                self.arm.step(np.zeros(6))
                return None
            self._arm_step(cmd.twist)
            return None
        # cut: blind PBVS move, then the sleeve stretches out
        cmd = move_toward(T_bel, self.T_cut, 2.0, 0.001, 0.5, "cut")
        self.record("cut", cmd.twist, False, None, None, self._truth(T_true))
        if cmd.done:
            c, R = self.camera.world.target_in(T_true)
            ok, reason, info = self.sleeve.capture(c, R, self.camera.world.fruit.semi_axes)
            self.final = info
            self.detail = reason
            if not ok:
                info.update(self.decompose(T_true, reason))
            return "success" if ok else "missed"
        if self.t - self.switch_times["cut"] > self.T_max - self.T_approach:
            self.detail = "cut move not finished in time"
            return "timeout"
        self._arm_step(cmd.twist)
        return None

    # ---- the record the failure's cause is read from (evaluation.control.attribute) ----------------------
    def _arm_step(self, twist) -> None:
        info = self.arm.step(twist)
        self.limit_steps += int(bool(getattr(info, "at_limit", False)))

    def _oracle(self, T_true):
        """The ground truth's measurement from the true camera pose (in the image, in the sensor's range)."""
        w = self.camera.world
        c, R = w.target_in(T_true)
        return fast_measurement(c, R, w.fruit.semi_axes, self.camera.intrinsics, self.camera.noise, None,
                                oracle=True)

    def _timeout_truth(self, T_true) -> None:
        """At a timeout: were the true errors inside the IBVS tolerances while the estimates were not?"""
        tol = np.asarray(self.controller_goal_tol(), float)
        o = self._oracle(T_true)
        if not o.ok or self._err is None:
            return
        e_true = np.abs(harvest_errors(o, self.controller_goal()))
        e_est = np.abs(self._err)
        held = (e_est > tol) & (e_true <= tol)
        if np.all(e_true <= tol) and held.any():
            self.final["blocked_by"] = "position" if held[:3].any() else "axis"

    def controller_goal_tol(self):
        inner = getattr(self.controller, "ibvs", None) or getattr(self.controller, "inner", None)
        return getattr(inner, "tol", HarvestIBVS.tol)

    def _acting(self):
        """The measurement the controller acts on: the first estimate while point-to-point PBVS drives (its
        goal), else the last usable one; (measurement, t, true camera pose) or None."""
        pbvs = isinstance(getattr(self.controller, "inner", None), PBVS) and self.controller.inner.update == "once"
        if (pbvs or getattr(self.controller, "phase", "") == "pbvs") and self._first is not None:
            return self._first
        return self._last_at

    def _estimate_errors(self) -> dict:
        """The acting estimate's own errors against the truth at its time: axis (deg, the larger of phi and
        theta) and centre (mm) -- for a target lost from view, whether a wrong estimate sent the camera away."""
        a = self._acting()
        if a is None:
            return {}
        m, t, T = a
        c, R = self.camera.world.target_in(T, t)
        phi, th = phi_theta_from_axis(R[:, 0])
        out = {"est_axis_err_deg": round(max(axial_diff_deg(m.phi_deg, phi), abs(m.theta_deg - th)), 3)}
        if m.center is not None:
            out["est_pos_err_mm"] = round(1000 * float(np.linalg.norm(np.asarray(m.center) - c)), 3)
        return out

    def decompose(self, T_end, reason: str) -> dict:
        """A miss's final error in three parts (the sleeve's axes; mm and deg): the estimate's own error at
        the measurement the controller acted on (``est_*``), the fruit's motion since (``motion_*``) and what
        the servo and cut left (``control_*``). Position: the last measurement (the cut's); axis: the first
        estimate for point-to-point PBVS (its goal), else the last."""
        w = self.camera.world
        out: dict = {}
        if self._last_at is None:
            return out
        m, t_m, T_m = self._last_at
        R_end = T_end[:3, :3]
        if m.center is not None:
            p_true, _ = w.target_in(T_m, t_m)
            e_est = R_end.T @ T_m[:3, :3] @ (np.asarray(m.center, float) - p_true)
            c_end, _ = w.target_base()
            c_m, _ = w.target_base(t_m)
            mot = R_end.T @ (c_end - c_m)
            c_cam, _ = w.target_in(T_end)
            d = c_cam - np.asarray(self.sleeve.offset, float)
            ctl = d + e_est - mot  # where a perfect estimate of a still fruit would have ended
            axes = [2] if "blades" in reason else [0, 1] if "opening" in reason else [0, 1, 2]
            out.update({"est_pos_err_mm": 1000 * float(np.linalg.norm(e_est[axes])),
                        "motion_mm": 1000 * float(np.linalg.norm(mot[axes])),
                        "control_pos_mm": 1000 * float(np.linalg.norm(ctl[axes]))})
        ma, t_a, T_a = self._acting()  # a miss comes after the cut: HVSC is in its IBVS phase
        _, R_true_a = w.target_in(T_a, t_a)
        phi_a, th_a = phi_theta_from_axis(R_true_a[:, 0])
        _, R_end_a = w.target_in(T_end, t_a)  # the fruit as it was then, seen from the final camera
        _, R_end_now = w.target_in(T_end)
        phi_ea, th_ea = phi_theta_from_axis(R_end_a[:, 0])
        phi_en, th_en = phi_theta_from_axis(R_end_now[:, 0])
        if "tilted" in reason:
            eps = ma.theta_deg - th_a
            out.update({"est_axis_err_deg": abs(eps), "motion_axis_deg": abs(th_en - th_ea),
                        "control_axis_deg": abs(th_ea + eps)})
        else:
            eps = wrap_axial_deg(ma.phi_deg - phi_a)
            out.update({"est_axis_err_deg": abs(eps), "motion_axis_deg": axial_diff_deg(phi_en, phi_ea),
                        "control_axis_deg": abs(wrap_axial_deg(phi_ea + eps))})
        return {k: round(float(v), 3) for k, v in out.items()}

    def outcome(self, status: str) -> Outcome:
        out = super().outcome(status)
        out.detail = self.detail or status
        out.final = dict(self.final)
        out.switch_times.update(self.controller.switch_times)
        out.extra_time_s = self.sleeve.cut_time_s if status in ("success", "missed") else 0.0
        out.final["limit_steps"] = self.limit_steps
        return out
