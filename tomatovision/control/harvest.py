"""One harvesting episode of the hybrid-visual-servo paper: servo to the operation position with a controller
(PBVS, IBVS, HVSC; constant or fuzzy gains), then the cut -- a blind PBVS move that puts the estimated fruit
centre at the stretched-out sleeve's opening (sec. 3.4, step 3) -- and the capture test (:mod:`.sleeve`).

Failures: ``lost`` when the target is not measured for ``lost_frames`` consecutive frames while the controller
needs it, ``timeout`` when the operation position is not reached by ``T_max`` (or the cut move by
``cut_timeout``), ``missed`` when the sleeve does not capture the fruit.
"""
from __future__ import annotations

import numpy as np

from .episode import Outcome, VisualServo
from .hvsc import HVSC, Single
from .ibvs import HarvestGoal, HarvestIBVS, default_gains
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
        controller.reset()

    def believed_pose(self) -> np.ndarray:
        """The camera pose the controller believes (forward kinematics with the believed hand-eye offset)."""
        return self.arm.camera_pose() @ self.T_cam_error

    def _truth(self, T_true):
        if not self.record_truth:
            return None
        from .ibvs import harvest_errors

        c, R = self.camera.world.target_in(T_true)
        m = fast_measurement(c, R, self.camera.world.fruit.semi_axes, self.camera.intrinsics, self.camera.noise,
                             None, oracle=True)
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
                return "timeout"
            m = self.camera.observe(T_true)
            if m.ok:
                self._lost, self._last = 0, m
            else:
                self._lost += 1
            cmd = self.controller.command(m, T_bel, self.t)
            feats = np.array([m.u, m.v, m.zc, m.phi_deg, m.theta_deg]) if m.ok else None
            self.record(cmd.mode, cmd.twist, m.ok, feats, cmd.errors, self._truth(T_true))
            if self._lost > self.lost_frames:
                self.detail = f"target lost from view ({m.reason})"
                return "lost"
            if cmd.done and self._last is not None and self._last.center is not None:
                self.switch_times.update(self.controller.switch_times)
                self.switch_times["cut"] = self.t
                p = np.asarray(self._last.center, float)
                self.T_cut = T_bel @ transl(p - np.asarray(self.sleeve.offset))
                self.phase = "cut"
                self.arm.step(np.zeros(6))
                return None
            self.arm.step(cmd.twist)
            return None
        # cut: blind PBVS move, then the sleeve stretches out
        cmd = move_toward(T_bel, self.T_cut, 2.0, 0.001, 0.5, "cut")
        self.record("cut", cmd.twist, False, None, None, self._truth(T_true))
        if cmd.done:
            c, R = self.camera.world.target_in(T_true)
            ok, reason, info = self.sleeve.capture(c, R, self.camera.world.fruit.semi_axes)
            self.final = info
            self.detail = reason
            return "success" if ok else "missed"
        if self.t - self.switch_times["cut"] > self.T_max - self.T_approach:
            self.detail = "cut move not finished in time"
            return "timeout"
        self.arm.step(cmd.twist)
        return None

    def outcome(self, status: str) -> Outcome:
        out = super().outcome(status)
        out.detail = self.detail or status
        out.final = dict(self.final)
        out.switch_times.update(self.controller.switch_times)
        out.extra_time_s = self.sleeve.cut_time_s if status in ("success", "missed") else 0.0
        return out
