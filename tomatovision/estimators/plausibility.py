"""What an estimator may believe: refuse rather than invent (docs/evaluation.md "Refusals").

Stated rules, not tuned to any dataset:

* ``TOMATO_RADIUS_M``: the volume-equivalent radii of real tomatoes, from a 12 mm cherry to a 130 mm
  beefsteak (diameters); a fitted or apparent radius outside it is not a tomato's.
* ``MIN_DEPTH_COVERAGE``: a region whose fruit pixels mostly lack depth (stereo holes, a fruit inside the
  camera's minimum range) gives no surface to fit; at least a quarter of them must have depth.
* the camera's depth range (``camera.CAMERA_MODELS`` min_z / max_z) where the intrinsics name a known camera.
"""
from __future__ import annotations

import numpy as np

from ..camera import CAMERA_MODELS

TOMATO_RADIUS_M = (0.006, 0.065)
MIN_DEPTH_COVERAGE = 0.25
RADIUS_AGREEMENT = 2.0  # a sphere fit within a factor 2 of the radius the box's apparent size gives


def camera_range(intrinsics) -> tuple[float, float] | None:
    """(min_z, max_z) metres of the camera the intrinsics name, or None for an unknown camera."""
    m = CAMERA_MODELS.get(getattr(intrinsics, "model", None))
    return (float(m["min_z"]), float(m["max_z"])) if m else None


def range_reason(z: float, intrinsics) -> str:
    """Why a measured depth ``z`` (m) cannot be the camera's ('' when it can)."""
    rng = camera_range(intrinsics)
    if rng is None:
        return ""
    lo, hi = rng
    if z < 0.9 * lo or z > hi:
        return (f"depth {z:.3f} m is outside the {intrinsics.model} camera's range [{lo:g}, {hi:g}] m")
    return ""


def radius_reason(r: float, what: str = "radius") -> str:
    """Why a radius (m) is not a tomato's ('' when it is)."""
    lo, hi = TOMATO_RADIUS_M
    if not (lo <= r <= hi):
        return f"{what} {r * 1000:.1f} mm is outside tomato sizes [{lo * 1000:g}, {hi * 1000:g}] mm"
    return ""


def coverage_reason(n_hit: int, n_pixels: int, what: str = "of the fruit's pixels have depth") -> str:
    """Why a region where ``n_hit`` of ``n_pixels`` pixels have usable depth cannot be fitted ('' when it can)."""
    if n_pixels <= 0:
        return "empty region"
    share = n_hit / n_pixels
    if share >= MIN_DEPTH_COVERAGE:
        return ""
    return f"only {100 * share:.0f} % {what} (< {100 * MIN_DEPTH_COVERAGE:.0f} %)"


def no_depth_hint(intrinsics) -> str:
    """A hint for a region without depth: the camera's minimum range, where the intrinsics name one."""
    rng = camera_range(intrinsics)
    return f" (a fruit nearer than the {intrinsics.model}'s minimum range {rng[0]:g} m has none)" if rng else ""


def inscribed_ellipse(bbox, shape: tuple[int, int], scale: float = 0.6) -> np.ndarray:
    """(H, W) mask of the ellipse inscribed in a COCO xywh box, shrunk by ``scale``: pixels a fruit covers."""
    x, y, w, h = (float(t) for t in bbox)
    v, u = np.mgrid[0:shape[0], 0:shape[1]]
    cu, cv = x + 0.5 * w - 0.5, y + 0.5 * h - 0.5
    a, b = max(0.5 * scale * w, 0.5), max(0.5 * scale * h, 0.5)
    return ((u - cu) / a) ** 2 + ((v - cv) / b) ** 2 <= 1.0
