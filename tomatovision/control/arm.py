"""A 6-DOF UR arm with an eye-in-hand camera, moved by resolved-rate control (camera twist -> joint rates).

Kinematics come from roboticstoolbox-python (imported lazily, it is slow to import): the UR5 is
``rtb.models.DH.UR5()`` (standard DH, the first paper's arm); the toolbox ships no UR10e, so the UR10e (the
second paper's arm) is an ``rtb.DHRobot`` built from Universal Robots' published DH table
(d1 = 0.1807, a2 = -0.6127, a3 = -0.57155, d4 = 0.17415, d5 = 0.11985, d6 = 0.11655 m). The camera is the
flange frame composed with a fixed ``T_flange_cam`` (the hand-eye offset), appended to the robot's ETS as an
``ET.SE3``, so the toolbox's C-accelerated ``ETS.eval`` / ``ETS.jacobe`` give the camera pose and the
camera-frame Jacobian directly (about 8 us each; 2 us through the compiled functions, see _fast_paths).

Joint limits (UR user manuals / ur_description joint_limits.yaml): positions +-2 pi, elbow +-pi; speeds
UR5 (CB3) 180 deg/s on every joint, UR10e 120 deg/s base and shoulder, 180 deg/s elbow and wrists.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

TWO_PI = 2.0 * math.pi

# published DH tables (standard DH): d, a, alpha per joint
UR10E_DH = dict(d=(0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655), a=(0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0),
                alpha=(math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0))

ARM_SPECS: dict[str, dict] = {
    "ur5": dict(qd_max=(math.pi,) * 6, source="rtb.models.DH.UR5"),
    "ur10e": dict(qd_max=(2.0944, 2.0944, math.pi, math.pi, math.pi, math.pi), source="rtb.DHRobot (UR DH table)"),
}
QLIM = np.array([[-TWO_PI, -TWO_PI, -math.pi, -TWO_PI, -TWO_PI, -TWO_PI],
                 [TWO_PI, TWO_PI, math.pi, TWO_PI, TWO_PI, TWO_PI]])
# elbow-up seeds (shoulder back, forearm forward, wrist level) for a camera looking along -x of the base
IK_SEEDS = {"ur5": np.array([0.0, -1.87, 1.87, 0.0, 1.57, math.pi]),
            "ur10e": np.array([0.0, -1.85, 2.12, -0.26, 1.57, math.pi])}
# a level camera looking along -x of the base (OpenCV axes: x = +y_base, y = -z_base, z = -x_base)
R_LEVEL = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
HOME_CAMERA = {"ur5": (-0.42, -0.11, 0.35), "ur10e": (-0.55, -0.17, 0.50)}


def home_camera_pose(model: str) -> np.ndarray:
    """The level, forward-looking home camera pose (4x4, base frame) used by the scenarios."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_LEVEL, HOME_CAMERA[model]
    return T


def dh_robot(model: str):
    """The roboticstoolbox DHRobot of ``model`` ("ur5" or "ur10e")."""
    import roboticstoolbox as rtb

    if model == "ur5":
        return rtb.models.DH.UR5()
    if model == "ur10e":
        links = [rtb.RevoluteDH(d=d, a=a, alpha=al) for d, a, al in zip(UR10E_DH["d"], UR10E_DH["a"],
                                                                        UR10E_DH["alpha"])]
        return rtb.DHRobot(links, name="UR10e", manufacturer="Universal Robots")
    raise ValueError(f"unknown arm model {model!r}; known: {sorted(ARM_SPECS)}")


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp_twist(xi: np.ndarray, dt: float) -> np.ndarray:
    """SE(3) increment (4x4) of a constant body twist ``xi`` = (v, w) applied for ``dt`` seconds."""
    v, w = np.asarray(xi[:3], float) * dt, np.asarray(xi[3:], float) * dt
    th = float(np.linalg.norm(w))
    W = skew(w)
    if th < 1e-9:
        R, V = np.eye(3) + W, np.eye(3) + 0.5 * W
    else:
        A, B, C = math.sin(th) / th, (1 - math.cos(th)) / th**2, (th - math.sin(th)) / th**3
        R = np.eye(3) + A * W + B * W @ W
        V = np.eye(3) + B * W + C * W @ W
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, V @ v
    return T


def rigid_inv(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (4x4)."""
    out = np.eye(4)
    Rt = T[:3, :3].T
    out[:3, :3], out[:3, 3] = Rt, -Rt @ T[:3, 3]
    return out


def pose_error(T: np.ndarray, T_goal: np.ndarray) -> np.ndarray:
    """(t, theta*u) of T^-1 T_goal expressed in the frame T: the displacement still to go, 6-vector."""
    D = rigid_inv(T) @ T_goal
    R = D[:3, :3]
    c = max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))
    th = math.acos(c)
    vee = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-9:
        tu = 0.5 * vee
    elif math.pi - th < 1e-6:  # near pi: axis from the symmetric part
        k = int(np.argmax(np.diag(R)))
        ax = (R[:, k] + np.eye(3)[k]) / math.sqrt(max(2.0 * (1.0 + R[k, k]), 1e-12))
        tu = th * ax
    else:
        tu = th / (2.0 * math.sin(th)) * vee
    return np.concatenate((D[:3, 3], tu))


def saturate(xi: np.ndarray, v_max: float, w_max: float) -> np.ndarray:
    """Scale the translational and rotational parts of a twist to norms <= v_max, w_max (keeps directions)."""
    out = np.array(xi, float)
    nv, nw = np.linalg.norm(out[:3]), np.linalg.norm(out[3:])
    if nv > v_max:
        out[:3] *= v_max / nv
    if nw > w_max:
        out[3:] *= w_max / nw
    return out


def _fast_paths(ets):
    """(fk, jacobe) for a 6-joint ETS: the toolbox's C extension called through ``roboticstoolbox.ets.fknm``
    with the ETS's compiled handle, skipping the per-call argument resolution of ``ETS.eval`` / ``ETS.jacobe``
    (about 8 -> 2.4 us and 9 -> 2.0 us a call); checked against the public methods, which are the fallback."""
    q = np.array([0.3, -1.1, 1.2, -0.4, 0.9, 0.2])
    try:
        from roboticstoolbox.ets import fknm

        handle = ets._fknm

        def fk(q):
            return fknm.ETS_fkine(handle, q, None, None, False)

        def jac(q):
            return fknm.ETS_jacobe(handle, q, None)

        if np.allclose(fk(q), ets.eval(q), atol=1e-12) and np.allclose(jac(q), ets.jacobe(q), atol=1e-12):
            return fk, jac
    except Exception:  # pragma: no cover - older/newer toolbox layouts
        pass
    return ets.eval, ets.jacobe


@dataclass
class StepInfo:
    qd: np.ndarray
    scaled: float  # factor applied to respect the joint speed limits (1 = none)
    at_limit: bool  # a joint was stopped at its position limit


@dataclass
class Arm:
    """UR arm + eye-in-hand camera; ``step(twist)`` applies a camera-frame twist for one period ``dt``.

    twist = (v_x, v_y, v_z, w_x, w_y, w_z) of the camera, expressed in the camera frame (OpenCV axes), m/s and
    rad/s. Joint rates: damped least squares ``qd = J^T (J J^T + lambda^2 I)^-1 twist`` with the camera-frame
    Jacobian J, then uniform scaling to the joint speed limits, an acceleration limit, and a stop at the joint
    position limits. The Cartesian twist is first saturated to ``v_max`` / ``w_max``.
    """

    model: str = "ur5"
    T_flange_cam: np.ndarray = field(default_factory=lambda: np.eye(4))
    dt: float = 1.0 / 30.0
    damping: float = 0.02
    v_max: float = 0.25
    w_max: float = 1.0
    qdd_max: float | None = 6.0  # rad/s^2 on every joint; None = no acceleration limit
    q0: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.model not in ARM_SPECS:
            raise ValueError(f"unknown arm model {self.model!r}; known: {sorted(ARM_SPECS)}")
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise ValueError(f"dt must be a positive number of seconds, got {self.dt!r}")
        import roboticstoolbox as rtb
        from spatialmath import SE3

        self.T_flange_cam = np.asarray(self.T_flange_cam, float)
        self.robot = dh_robot(self.model)
        self._ets_flange = self.robot.ets()
        self._ets = self._ets_flange * rtb.ET.SE3(SE3(self.T_flange_cam, check=False))
        self._fk, self._jac = _fast_paths(self._ets)
        self.qd_max = np.asarray(ARM_SPECS[self.model]["qd_max"], float)
        self.qlim = QLIM.copy()
        self._inv_qd_max = 1.0 / self.qd_max
        self._damp_eye = (self.damping**2) * np.eye(6)
        self._q = np.array(IK_SEEDS[self.model] if self.q0 is None else self.q0, float)
        self._T = None
        self.qd = np.zeros(6)

    @property
    def q(self) -> np.ndarray:
        return self._q

    @q.setter
    def q(self, value) -> None:
        self._q = np.array(value, float)
        self._T = None

    # ---- kinematics -----------------------------------------------------------------------------------
    def camera_pose(self, q: np.ndarray | None = None) -> np.ndarray:
        """Base-to-camera transform (4x4) at joints q (default: current; cached until q changes)."""
        if q is not None:
            return self._fk(np.asarray(q, float))
        if self._T is None:
            self._T = self._fk(self._q)
        return self._T

    def flange_pose(self, q: np.ndarray | None = None) -> np.ndarray:
        return self._ets_flange.eval(self.q if q is None else q)

    def camera_jacobian(self, q: np.ndarray | None = None) -> np.ndarray:
        """6x6 Jacobian mapping joint rates to the camera twist in the camera frame (rtb ``jacobe``)."""
        return self._jac(self._q if q is None else np.asarray(q, float))

    def ik_camera(self, T_base_cam: np.ndarray, q0: np.ndarray | None = None) -> np.ndarray | None:
        """Joints that put the camera at ``T_base_cam`` (rtb ``ik_LM`` from the elbow-up seed), or None."""
        base = IK_SEEDS[self.model]
        seeds = ([] if q0 is None else [np.asarray(q0, float)]) + [base]
        seeds += [base + d for d in (np.r_[0.5, 0, 0, 0, 0, 0], np.r_[-0.5, 0, 0, 0, 0, 0])]
        for s in seeds:
            sol = self._ets.ik_LM(np.asarray(T_base_cam, float), q0=s, ilimit=60, slimit=20, tol=1e-10)
            if sol.success and abs(sol.q[2]) < math.pi and np.all(np.abs(sol.q) <= TWO_PI):
                return np.asarray(sol.q, float)
        return None

    def set_camera(self, T_base_cam: np.ndarray, q0: np.ndarray | None = None) -> None:
        """Move the arm (instantly) so the camera is at ``T_base_cam``; ValueError when unreachable."""
        q = self.ik_camera(T_base_cam, q0)
        if q is None:
            raise ValueError(f"{self.model}: camera pose unreachable:\n{np.round(T_base_cam, 4)}")
        self.q, self.qd = q, np.zeros(6)

    # ---- motion -------------------------------------------------------------------------------------
    def manipulability(self, q: np.ndarray | None = None) -> float:
        """Yoshikawa's manipulability sqrt(det(J J^T)) of the camera Jacobian."""
        J = self.camera_jacobian(q)
        return math.sqrt(max(float(np.linalg.det(J @ J.T)), 0.0))

    def joint_rates(self, twist: np.ndarray) -> tuple[np.ndarray, float]:
        """Damped-least-squares joint rates for a camera twist, scaled to the speed limits; (qd, scale)."""
        J = self._jac(self._q)
        qd = J.T @ np.linalg.solve(J @ J.T + self._damp_eye, twist)
        ratio = float(np.max(np.abs(qd) * self._inv_qd_max))
        scale = 1.0 / ratio if ratio > 1.0 else 1.0
        return qd * scale, scale

    def step(self, twist) -> StepInfo:
        """Apply a camera-frame twist for one period: saturate, resolve, limit, integrate q."""
        xi = saturate(np.asarray(twist, float), self.v_max, self.w_max)
        if not np.all(np.isfinite(xi)):
            raise ValueError(f"non-finite twist {twist!r}")
        qd, scale = self.joint_rates(xi)
        if self.qdd_max is not None:
            dq = qd - self.qd
            lim = self.qdd_max * self.dt
            r = float(np.max(np.abs(dq))) / lim
            if r > 1.0:
                qd = self.qd + dq / r
        q_new = self.q + qd * self.dt
        lo, hi = self.qlim
        at_limit = bool(np.any(q_new < lo) or np.any(q_new > hi))
        if at_limit:
            q_new = np.clip(q_new, lo, hi)
            qd = (q_new - self.q) / self.dt
        self.q, self.qd = q_new, qd
        return StepInfo(qd, scale, at_limit)


@dataclass
class FreeCamera:
    """A free-flying camera (no arm): integrates the commanded twist exactly on SE(3). Same interface as Arm."""

    T: np.ndarray = field(default_factory=lambda: np.eye(4))
    dt: float = 1.0 / 30.0
    v_max: float = 10.0
    w_max: float = 10.0
    model: str = "free"

    def __post_init__(self) -> None:
        self.T = np.asarray(self.T, float).copy()
        self.q = np.zeros(6)
        self.qd = np.zeros(6)

    def camera_pose(self, q=None) -> np.ndarray:
        return self.T

    def set_camera(self, T_base_cam: np.ndarray, q0=None) -> None:
        self.T = np.asarray(T_base_cam, float).copy()

    def step(self, twist) -> StepInfo:
        xi = saturate(np.asarray(twist, float), self.v_max, self.w_max)
        self.T = self.T @ exp_twist(xi, self.dt)
        self.qd = xi
        return StepInfo(xi, 1.0, False)
