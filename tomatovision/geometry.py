"""Camera-frame geometry shared by the estimators, the evaluations' plots and the control simulation: ellipsoid
quadrics, their nearer ray intersection, and a sphere's image circle. Imports nothing of tomatovision, so any
layer may import it."""
from __future__ import annotations

import math

import numpy as np


def quadric_matrix(rotation: np.ndarray, semi_axes) -> np.ndarray:
    """M of an ellipsoid, ``(p - c)^T M (p - c) = 1``, with body axes ``rotation`` (columns) and ``semi_axes``."""
    return rotation @ np.diag(1.0 / np.square(np.asarray(semi_axes, float))) @ rotation.T


def nearer_root(a, b, cc) -> tuple[np.ndarray, np.ndarray]:
    """The nearer intersection of rays ``d`` (``d_z = 1``) with the ellipsoid (c, M), from ``a = d^T M d``,
    ``b = d^T M c`` and ``cc = c^T M c - 1``: ``(t, met)``, ``t = (b - sqrt(b^2 - a cc)) / a`` (= z) where the
    ray meets the surface (``met``: discriminant >= 0) and meaningless elsewhere. The callers form ``a`` and
    ``b`` for their own ray layouts (a pixel grid, a list of pixels)."""
    disc = b * b - a * cc
    met = disc >= 0
    with np.errstate(invalid="ignore"):
        t = (b - np.sqrt(np.maximum(disc, 0.0))) / a
    return t, met


def sphere_circle(center, radius: float, intrinsics) -> tuple[tuple[float, float], float] | None:
    """Image circle (centre px, radius px) approximating a sphere's outline (exact on the optical axis)."""
    c = np.asarray(center, float)
    d2 = float(c @ c) - radius * radius
    if c[2] <= 0 or d2 <= 0:
        return None
    u, v = intrinsics.project(c)
    return (float(u), float(v)), float(0.5 * (intrinsics.fx + intrinsics.fy) * radius / math.sqrt(d2))
