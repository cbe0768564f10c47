"""``sweep-3d`` (ours, beyond the paper): the approach direction from the masks *and the depth map*.

The ellipse rule of approach-direction-ellipse-yolov8.txt sees only where peduncle pixels fall in the image. Here
the stem pixels (peduncle and main-stem classes, as a segmenter gives them) are back-projected with their depth
and the end-effector sweep that defines the label (tomatovision.sweep) is run on those observed points: a stem in
front of the fruit within the end-effector's radius blocks the front, one behind it does not, and a truss crossing
the fruit's face counts as well as a peduncle. What it cannot see (stems hidden behind leaves or fruit, holes in
the depth) it cannot account for.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .. import sweep
from ..camera import CameraIntrinsics
from .approach import ApproachResult

SQRT_HALF = math.sqrt(0.5)


def stem_points(stem_mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics,
                edge_m: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Estimated centre-line points (N, 3) of the stems seen in ``stem_mask`` and their tube radii (N,).

    Stem pixels next to something nearer by more than ``edge_m`` are dropped: a stereo camera's flying pixels
    there mix the stem's depth with the occluder's and would put phantom stem points in front of the fruit.
    The local tube radius is the stem mask's half-width (the largest distance-transform value within 2 px, in
    metres at the pixel's depth); each surface point is pushed back along its ray by that radius, so the points
    and radii describe the tube as the label's centre lines do.
    """
    m = np.asarray(stem_mask, bool)
    if not m.any():
        return np.zeros((0, 3)), np.zeros(0)
    d = np.asarray(depth, np.float32)
    nearest = cv2.erode(np.where(d > 0, d, np.float32(np.inf)), cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3)))
    keep = m & (d > 0) & (nearest >= d - np.float32(edge_m))
    half = cv2.dilate(cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, 3), np.ones((5, 5), np.uint8))
    v, u = np.nonzero(keep)
    z = d[v, u].astype(np.float64)
    r = np.maximum(half[v, u] - 0.5, 0.5) * z / math.sqrt(intrinsics.fx * intrinsics.fy)
    p = intrinsics.backproject(np.stack([u, v], -1), z)
    p += p / np.linalg.norm(p, axis=1, keepdims=True) * r[:, None]
    return p, r


def fruit_centre(fruit_mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics
                 ) -> tuple[np.ndarray, float, dict[str, float]] | None:
    """Centre, radius and extents of the fruit from its mask and depth.

    Radius from the mask area (its pixel radius scaled at the centre depth); centre depth = median surface depth + r/sqrt(2) (the median depth of a sphere's
    visible cap lies r/sqrt(2) in front of its centre). Extents (how far the surface reaches toward each sweep):
    front from the nearest surface depth (2nd percentile), left/right from the mask's width, at least r.
    """
    m = np.asarray(fruit_mask, bool)
    inner = cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    z = depth[(inner if inner.sum() >= 8 else m) & (depth > 0)]
    if z.size < 4:
        return None
    v, u = np.nonzero(m)
    z_med = float(np.median(z))
    f = math.sqrt(intrinsics.fx * intrinsics.fy)
    rad_px = math.sqrt(m.sum() / math.pi)
    r = rad_px * z_med / max(f - SQRT_HALF * rad_px, 1.0)  # r = rad_px * zc / f with zc = z_med + r / sqrt(2)
    zc = z_med + SQRT_HALF * r
    c = intrinsics.backproject(np.array([u.mean(), v.mean()]), zc)
    half_w = 0.5 * (u.max() - u.min() + 1) * zc / intrinsics.fx
    extent = {"front": max(r, zc - float(np.percentile(z, 2))), "left": max(r, half_w), "right": max(r, half_w)}
    return c, r, extent


def classify_approach_sweep(fruit_mask: np.ndarray, stem_mask: np.ndarray | None, depth: np.ndarray,
                            intrinsics: CameraIntrinsics, *, points: np.ndarray | None = None,
                            radius: float = sweep.EE_RADIUS_M, length: float = sweep.SWEEP_LENGTH_M,
                            allow_blocked: bool = False, k: int = 3, margin: float = 0.005) -> ApproachResult:
    """Approach direction by the end-effector sweep on observed stem points (see the module docstring).

    stem_mask: bool (H, W) peduncle | main_stem pixels; or pass ``points`` = :func:`stem_points` once per frame.
    allow_blocked: return "blocked" when no direction is free (default: the direction with the widest gap, as a
    robot that must pick one of the three would). k: a gap is the k-th smallest lateral distance, so a few stray
    points do not block a direction. margin: a direction counts as free only with ``margin`` metres to spare
    (stems partly hidden and the estimated centre make the observed gap slightly optimistic).
    """
    res = ApproachResult("unknown", False, "", "none", method="sweep-3d", fit="-")
    est = fruit_centre(fruit_mask, depth, intrinsics)
    if est is None:
        res.reason = "fewer than 4 fruit pixels with depth"
        return res
    c, r, extent = est
    if points is None:
        points = stem_points(stem_mask, depth, intrinsics) if stem_mask is not None else (np.zeros((0, 3)), 0.0)
    pts, radii = points
    dirs = sweep.approach_directions(c)
    gaps = {n: sweep.gap(pts, c, d, -extent[n], radii, length, k) for n, d in dirs.items()}
    deep = {n: sweep.gap(pts, c, dirs[n], 0.0, radii, length, k) for n in ("left", "right")}
    res.label = sweep.decide(gaps, deep, radius + margin, allow_blocked)
    res.ok, res.rule = True, "sweep"
    res.truncated = bool(fruit_mask[0].any() or fruit_mask[-1].any() or fruit_mask[:, 0].any()
                         or fruit_mask[:, -1].any())
    res.extra = {"center": [float(x) for x in c], "radius_m": r, "n_points": int(len(pts)),
                 "gaps_m": {k: (round(v, 4) if math.isfinite(v) else None) for k, v in gaps.items()}}
    return res
