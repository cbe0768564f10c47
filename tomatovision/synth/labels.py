"""Ground-truth labels from the scene's 3D geometry (docs/conventions.md): approach, category, pose, visibility."""
from __future__ import annotations

import math

import numpy as np

from ..camera import CameraIntrinsics
from ..conventions import phi_theta_from_axis
from ..labels import FruitLabel
from .. import sweep
from ..sweep import EE_RADIUS_M, SWEEP_LENGTH_M, approach_directions
from .scene import Fruit, Scene

CATEGORY_LIMITS_DEG = (60.0, 120.0)  # I below, III above, II between


def resample(points: np.ndarray, step: float = 0.002) -> np.ndarray:
    """A polyline resampled so consecutive points are at most ``step`` metres apart (keeps the vertices)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    n = np.maximum(np.ceil(seg / step).astype(int), 1)
    t = np.concatenate([np.arange(k) / k for k in n])
    i = np.repeat(np.arange(len(seg)), n)
    return np.vstack([points[i] + (points[i + 1] - points[i]) * t[:, None], points[-1:]])


def tube_points(scene: Scene, step: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """Centre-line points (N, 3) of every stem tube, at most ``step`` apart, and their radii (N,)."""
    if not scene.tubes:
        return np.zeros((0, 3)), np.zeros(0)
    pts = [resample(t.points, step) for t in scene.tubes]
    return np.concatenate(pts), np.concatenate([np.full(len(p), t.radius) for p, t in zip(pts, scene.tubes)])


def approach_label(f: Fruit, scene: Scene, radius: float = EE_RADIUS_M,
                   length: float = SWEEP_LENGTH_M) -> tuple[str, dict[str, float]]:
    """The approach label from the true stem geometry (tomatovision.sweep): front, left, right or blocked.

    ``radius`` is the end-effector's, ``length`` how far before the fruit the sweep starts (the protocol)."""
    pts, radii = tube_points(scene)
    dirs = approach_directions(f.center)
    gaps = {k: sweep.gap(pts, f.center, d, -f.support(d), radii, length) for k, d in dirs.items()}
    deep = {k: sweep.gap(pts, f.center, dirs[k], 0.0, radii, length) for k in ("left", "right")}
    label = sweep.decide(gaps, deep, radius)
    return label, {k: (round(v, 4) if math.isfinite(v) else 1.0) for k, v in gaps.items()}


def category(f: Fruit) -> tuple[str, float]:
    """Category I / II / III from the angle between the peduncle direction and the direction to the camera."""
    to_cam = -f.center / np.linalg.norm(f.center)
    alpha = math.degrees(math.acos(np.clip(np.dot(f.peduncle_dir, to_cam), -1, 1)))
    lo, hi = CATEGORY_LIMITS_DEG
    return ("I" if alpha < lo else "III" if alpha > hi else "II"), alpha


def silhouette_area(f: Fruit, intr: CameraIntrinsics) -> int:
    """Pixels whose ray hits the ellipsoid, on an unbounded image plane (counts pixels beyond the border)."""
    c = f.center
    r = max(f.semi_axes)
    if c[2] - r <= 1e-3:
        return 0
    u0, u1 = intr.fx * (c[0] - r) / (c[2] - r) + intr.cx, intr.fx * (c[0] + r) / (c[2] - r) + intr.cx
    v0, v1 = intr.fy * (c[1] - r) / (c[2] - r) + intr.cy, intr.fy * (c[1] + r) / (c[2] - r) + intr.cy
    lo_u, hi_u = math.floor(min(u0, u1)) - 2, math.ceil(max(u0, u1)) + 2
    lo_v, hi_v = math.floor(min(v0, v1)) - 2, math.ceil(max(v0, v1)) + 2
    u, v = np.meshgrid(np.arange(lo_u, hi_u + 1), np.arange(lo_v, hi_v + 1))
    d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones(u.shape)], -1).reshape(-1, 3)
    m = f.quadric()
    dmd = np.einsum("ni,ij,nj->n", d, m, d)
    dmc = d @ (m @ c)
    cmc = c @ m @ c - 1
    return int(((dmc**2 - dmd * cmc) >= 0).sum())


def fruit_label(f: Fruit, scene: Scene, intr: CameraIntrinsics, visible_px: int, fruit_id: int,
                protocol: dict | None = None) -> FruitLabel:
    phi, theta = phi_theta_from_axis(f.axis)
    protocol = protocol or sweep.protocol()
    approach, gaps = approach_label(f, scene, protocol["ee_radius_m"], protocol["sweep_length_m"])
    cat, alpha = category(f)
    full = silhouette_area(f, intr)
    a, b, c = f.semi_axes
    return FruitLabel(
        fruit_id=fruit_id, center=tuple(float(x) for x in f.center), semi_axes=(a, b, c),
        growth_axis=tuple(float(x) for x in f.axis), phi_deg=phi, theta_deg=theta, approach=approach,
        category=cat, visible_fraction=min(1.0, visible_px / full) if full else 0.0,
        distance_m=float(np.linalg.norm(f.center)), radius_m=float((a * b * c) ** (1 / 3)),
        fruit_type=f.fruit_type, ripeness=f.ripeness, clearance_m=gaps, peduncle_angle_deg=alpha)
