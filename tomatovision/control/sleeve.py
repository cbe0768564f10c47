"""The cutting-and-clipping sleeve of the hybrid-visual-servo paper (sec. 2.2) and its capture test.

A rectangular sleeve below the camera stretches out along the optical axis, captures the fruit, and its back
blade cuts the stem. Geometry (ours; the paper gives no dimensions): the opening is ``width`` x ``height``
(camera x by camera y) with its centre at ``offset`` in the camera frame when stretched out, and fruit centres
within +-``depth/2`` of the opening plane lie between the blades. The fruit is captured when its ellipsoid fits
through the opening -- ``|x| + s_x <= width/2`` and ``|y| + s_y <= height/2`` with ``s_x, s_y`` the fruit's
half-extents along the sleeve axes (support function) -- its centre is between the blades, and its growth axis
is within ``tol_phi_deg`` (in the image plane, from the sleeve's long side) and ``tol_theta_deg`` (out of it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..conventions import axial_diff_deg, phi_theta_from_axis


@dataclass(frozen=True)
class Sleeve:
    width: float = 0.045
    height: float = 0.060
    depth: float = 0.040
    offset: tuple[float, float, float] = (0.0, 0.05, 0.39)  # opening centre in the camera frame, stretched out
    tol_phi_deg: float = 15.0
    tol_theta_deg: float = 20.0
    cut_time_s: float = 1.5  # stretch out, cut and return (added to the servo time)

    def capture(self, center_cam: np.ndarray, rotation_cam: np.ndarray, semi_axes) -> tuple[bool, str, dict]:
        """(captured, reason, details) for a fruit (centre, body axes, semi-axes) in the camera frame."""
        d = np.asarray(center_cam, float) - np.asarray(self.offset, float)
        m_inv = rotation_cam @ np.diag(np.square(np.asarray(semi_axes, float))) @ rotation_cam.T
        sx, sy = math.sqrt(m_inv[0, 0]), math.sqrt(m_inv[1, 1])
        phi, theta = phi_theta_from_axis(rotation_cam[:, 0])
        dphi = axial_diff_deg(phi, 0.0)
        info = {"dx_m": float(d[0]), "dy_m": float(d[1]), "dz_m": float(d[2]), "pos_err_m": float(np.linalg.norm(d)),
                "phi_err_deg": dphi, "theta_err_deg": abs(theta), "margin_x_m": self.width / 2 - abs(d[0]) - sx,
                "margin_y_m": self.height / 2 - abs(d[1]) - sy}
        if info["margin_x_m"] < 0 or info["margin_y_m"] < 0:
            return False, "fruit outside the sleeve opening", info
        if abs(d[2]) > self.depth / 2:
            return False, "fruit not between the blades", info
        if dphi > self.tol_phi_deg:
            return False, f"axis {dphi:.1f} deg from the sleeve (> {self.tol_phi_deg})", info
        if abs(theta) > self.tol_theta_deg:
            return False, f"axis tilted {abs(theta):.1f} deg out of the image plane (> {self.tol_theta_deg})", info
        return True, "captured", info
