"""Angle conventions, defined once (see docs/conventions.md).

Growth axis ``a``: unit vector along the fruit's symmetry (calyx-to-blossom) axis in the camera frame,
sign-normalised so that it points down the image (a_y > 0; a_x > 0 if a_y == 0).

phi   -- polar angle, degrees in (-90, 90]: angle of the axis' image-plane projection measured from the
         image v axis (down) toward +u (right); eq. (1) of the hybrid-visual-servo paper as written,
         phi = atan((u1 - u2) / (v1 - v2)).
theta -- azimuth, degrees in [-90, 90]: elevation of the axis out of the image plane, positive when the
         lower end (larger v) is farther from the camera; eq. (2)/(7), theta = atan(d_e / l).
"""
from __future__ import annotations

import math

import numpy as np


def normalise_axis(axis) -> np.ndarray:
    """Unit axis with the project's sign convention (a_y > 0, else a_x > 0, else a_z > 0)."""
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n == 0:
        raise ValueError(f"axis must be a non-zero finite vector, got {axis!r}")
    a = a / n
    for c in (a[1], a[0], a[2]):
        if abs(c) > 1e-12:
            return a if c > 0 else -a
    return a


def phi_theta_from_axis(axis) -> tuple[float, float]:
    """(phi, theta) in degrees of a growth axis in the camera frame."""
    ax, ay, az = normalise_axis(axis)
    inplane = math.hypot(ax, ay)
    phi = math.degrees(math.atan2(ax, ay)) if inplane > 1e-12 else 0.0
    if phi <= -90.0:  # a_y == 0 with a_x < 0 cannot happen after normalisation; keep the interval closed
        phi += 180.0
    theta = math.degrees(math.atan2(az, inplane))
    return phi, theta


def axis_from_phi_theta(phi_deg: float, theta_deg: float) -> np.ndarray:
    """Unit growth axis in the camera frame for (phi, theta) in degrees; inverse of phi_theta_from_axis."""
    p, t = math.radians(phi_deg), math.radians(theta_deg)
    return normalise_axis([math.sin(p) * math.cos(t), math.cos(p) * math.cos(t), math.sin(t)])


def phi_from_paper_x_axis(phi_x_deg: float) -> float:
    """Convert a polar angle measured from the image x axis (the paper's prose) to ours (from v)."""
    phi = 90.0 - phi_x_deg
    return wrap_axial_deg(phi)


def wrap_axial_deg(angle: float) -> float:
    """Wrap an axial (180-degree periodic) angle to (-90, 90]."""
    a = (angle + 90.0) % 180.0 - 90.0
    return 90.0 if a == -90.0 else a


def axial_diff_deg(a: float, b: float) -> float:
    """Absolute difference of two axial angles (180-degree periodic), in [0, 90]."""
    return abs(wrap_axial_deg(a - b))
