"""Observation and grasp procedures of the soft-gripper paper (sec. IV): the primitives dir and from2vec
(eq. (1) and the rotation of sec. IV.B), the second viewpoints of L2VA (eqs. (2), (3)) and B2VA (eqs. (4),
(5)), the grasp pose (eqs. (6), (7)), and the three procedures L1VA, L2VA, B2VA as episodes.

Rotation composition. Eqs. (3), (5), (7) write ``R_1 = R_0 from2vec(z_0, v)`` with both vectors in the base
frame; post-multiplying a base-frame rotation does not turn z_0 onto v in general. We apply
``R_1 = from2vec(z_0, v) R_0`` (base-frame vectors, pre-multiplied), which equals the paper's form with the two
vectors expressed in the frame {C0} -- and gives ``R_1 z = v`` exactly (tested).

Procedure (each step a phase of the episode): observe from the home pose until the target is acquired (6
consecutive estimates within ``consistency_m`` of their mean, sec. IV.A; their mean is the target), then
L1VA: grasp along the line of sight from the home camera; L2VA: move to the second view on the line of sight at
``d_obs`` (eqs. (2), (3)), observe again, grasp along that line of sight; B2VA: move to the view ``d_obs`` below
the target looking up along ``v_bot`` (eqs. (4), (5)), observe, grasp from below. A grasp is a Cartesian move to a
pre-grasp pose ``d_pre`` back along ``v_grasp``, a straight approach at ``v_approach`` to the grasp pose
(eq. (6), ``d_grasp`` ~ 0), and the cup test (:mod:`.cup`). Motions are straight Cartesian moves under the arm's
limits (the paper plans with MoveIt; obstacles are not avoided and contacts are not simulated).
"""
from __future__ import annotations

import math

import numpy as np

from .arm import pose_error, rigid_inv, saturate
from .cup import SoftCup, stem_contact
from .episode import Outcome, VisualServo
from .perception import fast_measurement

PROCEDURES = ("l1va", "l2va", "b2va")


def direction(a, b) -> np.ndarray:
    """Eq. (1): dir(a, b) = (b - a) / ||b - a||, the unit direction from a to b."""
    d = np.asarray(b, float) - np.asarray(a, float)
    n = float(np.linalg.norm(d))
    if n == 0 or not math.isfinite(n):
        raise ValueError(f"dir(a, b) needs two distinct finite points, got {a!r} and {b!r}")
    return d / n


dir = direction  # noqa: A001 - the paper's name for the primitive


def from2vec(a, b) -> np.ndarray:
    """from2vec(a, b): the rotation about a x b (normalised) by acos(a . b), taking unit a onto unit b.

    a = b gives the identity; a = -b a half turn about an axis perpendicular to a.
    """
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    c = float(np.clip(a @ b, -1.0, 1.0))
    axis = np.cross(a, b)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        axis = np.cross(a, ref)
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    ang = math.acos(c)
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def l2va_view(T_C0: np.ndarray, t_T: np.ndarray, d_obs: float) -> np.ndarray:
    """Eqs. (2), (3): the second camera pose on the line of sight, d_obs before the target, looking at it."""
    v_los = direction(T_C0[:3, 3], t_T)
    return _pose(from2vec(T_C0[:3, 2], v_los) @ T_C0[:3, :3], np.asarray(t_T, float) - d_obs * v_los)


def b2va_view(T_C0: np.ndarray, t_T: np.ndarray, d_obs: float, v_bot=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Eqs. (4), (5): the second camera pose d_obs from the target against ``v_bot``, optical axis along it."""
    v = np.asarray(v_bot, float) / np.linalg.norm(v_bot)
    return _pose(from2vec(T_C0[:3, 2], v) @ T_C0[:3, :3], np.asarray(t_T, float) - d_obs * v)


def grasp_pose(T_C1: np.ndarray, t_T: np.ndarray, v_grasp: np.ndarray, d_grasp: float = 0.0) -> np.ndarray:
    """Eqs. (6), (7): the gripper pose d_grasp before the target along v_grasp, its z axis along v_grasp."""
    v = np.asarray(v_grasp, float) / np.linalg.norm(v_grasp)
    return _pose(from2vec(T_C1[:3, 2], v) @ T_C1[:3, :3], np.asarray(t_T, float) - d_grasp * v)


class GraspServo(VisualServo):
    """One L1VA / L2VA / B2VA trial: ``run()`` -> Outcome (final: the cup test's details).

    ``T_flange_gripper``: the gripper TCP (cup centre) in the flange frame; the arm's ``T_flange_cam`` is the
    camera's. ``T_cam_error`` is the error of the believed hand-eye transform (for calibration sweeps).
    """

    def __init__(self, arm, camera, procedure: str, *, T_flange_gripper: np.ndarray, cup: SoftCup | None = None,
                 d_obs: float = 0.20, d_grasp: float = 0.0, d_pre: float = 0.10, v_bot=(0.0, 0.0, 1.0),
                 v_approach: float = 0.05, n_obs: int = 6, consistency_m: float = 0.02, obs_timeout: float = 3.0,
                 move_timeout: float = 8.0, T_max: float = 40.0, T_cam_error: np.ndarray | None = None,
                 lam: float = 1.5):
        if procedure not in PROCEDURES:
            raise ValueError(f"unknown procedure {procedure!r}; known: {PROCEDURES}")
        super().__init__(arm, camera, T_max=T_max, name=procedure)
        self.procedure = procedure
        self.cup = cup or SoftCup()
        self.T_fg = np.asarray(T_flange_gripper, float)
        self.T_gc = rigid_inv(self.T_fg) @ arm.T_flange_cam  # camera in the gripper frame
        self.d_obs, self.d_grasp, self.d_pre = float(d_obs), float(d_grasp), float(d_pre)
        self.v_bot = np.asarray(v_bot, float) / np.linalg.norm(v_bot)
        self.v_approach, self.n_obs, self.consistency_m = float(v_approach), int(n_obs), float(consistency_m)
        self.obs_timeout, self.move_timeout, self.lam = float(obs_timeout), float(move_timeout), float(lam)
        self.T_cam_error = np.eye(4) if T_cam_error is None else np.asarray(T_cam_error, float)
        self.phase, self.phase_t0 = "observe0", 0.0
        self.run_buf: list[np.ndarray] = []
        self.estimates: dict[str, np.ndarray] = {}
        self.T_C0 = self.believed()
        self.plan: list[tuple[str, np.ndarray]] = []
        self.final: dict = {}
        self.detail = ""
        self.v_grasp: np.ndarray | None = None
        self.limit_steps = 0  # steps a joint spent stopped at its limit (a timeout's cause)

    def believed(self) -> np.ndarray:
        return self.arm.camera_pose() @ self.T_cam_error

    def _enter(self, phase: str) -> None:
        self.phase, self.phase_t0 = phase, self.t
        self.switch_times[phase] = self.t

    def _observe(self) -> str | None:
        T = self.believed()
        m = self.camera.observe(self.arm.camera_pose())
        feats = np.array([m.u, m.v, m.zc, m.phi_deg, m.theta_deg]) if m.ok else None
        self.record(self.phase, np.zeros(6), m.ok, feats)
        if m.ok and m.center is not None:
            p = T[:3, :3] @ m.center + T[:3, 3]
            if self.run_buf and np.linalg.norm(p - np.mean(self.run_buf, 0)) > self.consistency_m:
                self.run_buf = []
            self.run_buf.append(p)
        else:
            self.run_buf = []
        if len(self.run_buf) >= self.n_obs:
            est = np.mean(self.run_buf, 0)
            self.run_buf = []
            self.est_t = self.t  # when the estimate was made (the fruit may move after: greenhouse)
            return est
        if self.t - self.phase_t0 >= self.obs_timeout:
            self.detail = f"target not acquired in {self.phase} ({m.reason or 'inconsistent estimates'})"
            self.final["in_view"] = self._in_view()  # the failure's cause: was the target truly measurable?
            return "lost"
        return None

    def _in_view(self) -> bool:
        """Whether the target is truly in view (in the image, in the sensor's range): the oracle's measurement
        from the true camera pose."""
        w = self.camera.world
        c, R = w.target_in(self.arm.camera_pose())
        return bool(fast_measurement(c, R, w.fruit.semi_axes, self.camera.intrinsics, self.camera.noise, None,
                                     oracle=True).ok)

    def _camera_goal_of_gripper(self, T_G: np.ndarray) -> np.ndarray:
        return T_G @ self.T_gc

    def _plan_grasp(self, T_view: np.ndarray, t_T: np.ndarray) -> None:
        if self.procedure == "b2va":
            v = self.v_bot
        else:
            v = direction(T_view[:3, 3], t_T)
        self.v_grasp = v
        T_G2 = grasp_pose(T_view, t_T, v, self.d_grasp)
        T_pre = T_G2.copy()
        T_pre[:3, 3] = T_G2[:3, 3] - self.d_pre * v
        self.T_G2 = T_G2
        self.plan = [("move-pregrasp", self._camera_goal_of_gripper(T_pre)),
                     ("approach", self._camera_goal_of_gripper(T_G2))]

    def step(self) -> str | None:
        if self.phase.startswith("observe"):
            est = self._observe()
            if isinstance(est, str):
                return est
            if est is None:
                return None
            self.estimates[self.phase] = est
            if self.phase == "observe0" and self.procedure != "l1va":
                T_C1 = l2va_view(self.T_C0, est, self.d_obs) if self.procedure == "l2va" else \
                    b2va_view(self.T_C0, est, self.d_obs, self.v_bot)
                self.plan = [("move-view", T_C1)]
                self._enter("move-view")
            else:
                self._plan_grasp(self.T_C0 if self.phase == "observe0" else self.believed(), est)
                self._enter(self.plan[0][0])
            return None
        name, T_goal = self.plan[0]
        T = self.believed()
        err = pose_error(T, T_goal)
        tw = self.lam * err
        if name == "approach":
            tw = saturate(tw, self.v_approach, 0.3)
        done = np.linalg.norm(err[:3]) <= 0.002 and math.degrees(np.linalg.norm(err[3:])) <= 1.0
        self.record(name, tw, False)
        if done:
            self.plan.pop(0)
            if name == "move-view":
                self._enter("observe1")
                return None
            if name == "approach":
                return self._close()
            self._enter(self.plan[0][0])
            return None
        if self.t - self.phase_t0 > self.move_timeout:
            self.detail = f"{name} not finished in {self.move_timeout:.0f} s (arm limits)"
            return "timeout"
        self.limit_steps += int(bool(getattr(self.arm.step(tw), "at_limit", False)))
        return None

    def _close(self) -> str:
        w = self.camera.world
        c, R = w.target_base()
        T_G = self.arm.flange_pose() @ self.T_fg
        v_ref = w.pose()[:3, :3].T @ self.v_grasp
        gap = stem_contact(w.scene, w.target, v_ref, sweep_m=self.cup.sweep_m)
        ok, reason, info = self.cup.grasp(c, R, w.fruit.semi_axes, T_G[:3, 3], self.v_grasp, stem_gap_m=gap)
        est = self.estimates.get("observe1", self.estimates.get("observe0"))
        info["est_err_m"] = float(np.linalg.norm(est - c)) if est is not None else math.nan
        if est is not None and getattr(self, "est_t", None) is not None:  # the estimate's own error, the motion
            c_then, _ = w.target_base(self.est_t)
            info["est_pos_err_mm"] = round(1000 * float(np.linalg.norm(est - c_then)), 3)
            info["motion_mm"] = round(1000 * float(np.linalg.norm(c - c_then)), 3)
        self.final, self.detail = info, reason
        self.switch_times["grasp"] = self.t
        return "success" if ok else "missed"

    def outcome(self, status: str) -> Outcome:
        out = super().outcome(status)
        out.detail = self.detail or status
        out.final = dict(self.final)
        out.final["limit_steps"] = self.limit_steps
        out.extra_time_s = self.cup.close_time_s if status in ("success", "missed") else 0.0
        return out
