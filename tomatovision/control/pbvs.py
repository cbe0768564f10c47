"""Position-based visual servoing (hybrid-visual-servo paper, sec. 3.1): a goal camera pose from the estimated
3-D target, then a Cartesian point-to-point motion to it.

Eq. (3), ``z [u v 1]^T = A B [X Y Z 1]^T``, links the target in the base frame to its pixel; the estimators
invert it (``p = z A^-1 [u v 1]^T``, the position estimator's back-projection), and the current camera pose
(forward kinematics composed with the believed hand-eye transform) takes p to the base frame. The goal puts
the target at the operation position -- its centroid on pixel (u0, v0) at centroid depth z_d -- and turns the
camera about its optical axis by e5 and about its x axis by -e4 so that the growth axis reaches
(phi_d, theta_d) (sec. 2.4's angles define the target's rotation ``R_T^C``).

The motion law is the classic PBVS ``v = lambda t_err``, ``w = lambda theta u_err`` in the current camera frame
(the displacement ``T^-1 T_goal``), saturated by the arm. ``update="once"`` (point-to-point, the paper's PBVS
"need not frequently capture images") fixes the goal from the first usable measurement; ``"continuous"``
recomputes it every frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..camera import CameraIntrinsics
from .arm import pose_error
from .ibvs import Command, HarvestGoal, harvest_errors
from .perception import Measurement


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transl(t) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def goal_from_measurement(m: Measurement, goal: HarvestGoal, intr: CameraIntrinsics, *,
                          orient: bool = True) -> np.ndarray:
    """Relative camera motion T_rel (4x4, in the current camera frame) that brings the measured target to the
    operation position (and, with ``orient``, its axis to (phi_d, theta_d))."""
    if m.center is None:
        raise ValueError("the measurement has no 3-D target estimate")
    p = np.asarray(m.center, float)
    e = harvest_errors(m, goal)
    R = rot_z(math.radians(e[4])) @ rot_x(-math.radians(e[3])) if orient else np.eye(3)
    z_star = goal.z_d + (p[2] - m.zc)  # centre depth when the centroid depth is z_d
    p_star = z_star * np.array([(goal.u0 - intr.cx) / intr.fx, (goal.v0 - intr.cy) / intr.fy, 1.0])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p - R @ p_star
    return T


@dataclass
class PBVS:
    """Point-to-point PBVS to the operation position; ``done`` when within (tol_t m, tol_r deg) of the goal."""

    intrinsics: CameraIntrinsics
    goal: HarvestGoal
    lam: float = 1.5
    update: str = "once"
    orient: bool = True
    tol_t: float = 0.002
    tol_r: float = 0.5
    name: str = "pbvs"
    T_goal: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.update not in ("once", "continuous"):
            raise ValueError(f"update must be 'once' or 'continuous', got {self.update!r}")

    def reset(self) -> None:
        self.T_goal = None

    def command(self, m: Measurement, T_cam_believed: np.ndarray) -> Command:
        """Twist toward the goal; the goal is (re)computed from ``m`` as ``update`` says."""
        e = harvest_errors(m, self.goal) if m.ok else None
        if m.ok and m.center is not None and (self.T_goal is None or self.update == "continuous"):
            self.T_goal = T_cam_believed @ goal_from_measurement(m, self.goal, self.intrinsics, orient=self.orient)
        if self.T_goal is None:
            return Command(np.zeros(6), self.name, e, False, {"reason": "no target estimate yet"})
        return move_toward(T_cam_believed, self.T_goal, self.lam, self.tol_t, self.tol_r, self.name, e)


def move_toward(T: np.ndarray, T_goal: np.ndarray, lam: float, tol_t: float, tol_r_deg: float, name: str,
                errors=None) -> Command:
    """PBVS law toward a goal pose: twist = lam * (t, theta u) of T^-1 T_goal; done inside the tolerances."""
    err = pose_error(T, T_goal)
    dt, dr = float(np.linalg.norm(err[:3])), math.degrees(float(np.linalg.norm(err[3:])))
    done = dt <= tol_t and dr <= tol_r_deg
    return Command(lam * err, name, errors, done, {"dist_m": dt, "angle_deg": dr})
