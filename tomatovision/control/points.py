"""The standard IBVS test of the literature as an episode: four coplanar points, the classic law
``v = -lambda L^+ (s - s*)`` (:class:`~tomatovision.control.ibvs.PointIBVS`), a free-flying camera or the arm.

From a pure translation or a combined rotation and translation the features converge; from a rotation of pi
about the optical axis the classic law with the current interaction matrix sends the image points straight
through the centre and the camera retreats along its axis without converging (Chaumette, "Potential problems
of stability and convergence in image-based and position-based visual servoing", 1998).
"""
from __future__ import annotations

import numpy as np

from ..camera import CameraIntrinsics
from .arm import rigid_inv
from .episode import Outcome, VisualServo
from .ibvs import PointIBVS


class PointServo(VisualServo):
    """IBVS on world points; success when every feature is within ``tol_px`` of its goal."""

    def __init__(self, camera_body, points_base: np.ndarray, T_desired: np.ndarray, intrinsics: CameraIntrinsics,
                 *, lam: float = 0.8, depth: str = "current", tol_px: float = 1.0, T_max: float = 10.0):
        super().__init__(camera_body, None, T_max=T_max, name=f"ibvs-points ({depth} L)")
        self.P = np.asarray(points_base, float)
        self.intr = intrinsics
        uv_star, z_star = self.project(T_desired)
        self.ctrl = PointIBVS(intrinsics, uv_star, z_star, lam=lam, depth=depth, tol_px=tol_px)
        self.detail = ""
        self.error_labels = tuple(f"{a}{i + 1} (px)" for i in range(len(self.P)) for a in ("u", "v"))

    def project(self, T_base_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T = rigid_inv(T_base_cam)
        p = self.P @ T[:3, :3].T + T[:3, 3]
        return self.intr.project(p), p[:, 2]

    def step(self) -> str | None:
        T = self.arm.camera_pose()
        uv, z = self.project(T)
        if np.any(z <= 0.01):
            self.detail = "a point went behind the camera"
            return "lost"
        cmd = self.ctrl.command(uv, z)
        self.record(cmd.mode, cmd.twist, True, None, cmd.errors)
        if cmd.done:
            self.detail = f"converged (max error {cmd.info['max_err_px']:.2f} px)"
            return "success"
        self.arm.step(cmd.twist)
        return None

    def outcome(self, status: str) -> Outcome:
        out = super().outcome(status)
        uv, z = self.project(self.arm.camera_pose())
        err = float(np.abs((uv - self.ctrl.s_star)).max())
        out.detail = self.detail or f"not converged (max error {err:.1f} px)"
        out.final = {"max_err_px": err, "mean_depth_m": float(z.mean())}
        return out
