"""Camera-frame geometry shared across layers (imports nothing of tomatovision, so any layer may import it):
a sphere's image circle (the position evaluation's plots)."""
from __future__ import annotations

import math

import numpy as np


def sphere_circle(center, radius: float, intrinsics) -> tuple[tuple[float, float], float] | None:
    """Image circle (centre px, radius px) approximating a sphere's outline (exact on the optical axis)."""
    c = np.asarray(center, float)
    d2 = float(c @ c) - radius * radius
    if c[2] <= 0 or d2 <= 0:
        return None
    u, v = intrinsics.project(c)
    return (float(u), float(v)), float(0.5 * (intrinsics.fx + intrinsics.fy) * radius / math.sqrt(d2))
