"""Ground-truth labels from the scene's 3D geometry (docs/conventions.md): approach, category, pose, visibility."""
from __future__ import annotations

import math

import numpy as np

from ..camera import CameraIntrinsics
from ..conventions import phi_theta_from_axis
from ..labels import FruitLabel
from .scene import Fruit, Scene

EE_RADIUS_M = 0.040  # end-effector radius swept toward the fruit
SWEEP_LENGTH_M = 0.25  # how far out the sweep starts
CATEGORY_LIMITS_DEG = (60.0, 120.0)  # I below, III above, II between


def approach_directions(f: Fruit) -> dict[str, np.ndarray]:
    """Unit motion directions of the end-effector: front along the line of sight, left/right across it."""
    los = f.center / np.linalg.norm(f.center)
    x = np.array([1.0, 0.0, 0.0])
    across = x - np.dot(x, los) * los
    across /= np.linalg.norm(across)
    return {"front": los, "left": across, "right": -across}


def clearance(f: Fruit, direction: np.ndarray, scene: Scene, length: float = SWEEP_LENGTH_M,
              stop: float | None = None) -> float:
    """Smallest lateral gap (m) between the approach axis and any stem tube in the swept region.

    The end-effector moves along ``direction`` toward the centre; the swept region is the cylinder around the
    axis through the centre, from ``length`` outside up to the axial offset ``stop`` (default: the fruit's
    surface plane, -support along the direction). A tube point at lateral distance rho with radius r leaves a
    gap rho - r; the direction is free when the smallest gap exceeds the end-effector radius.
    """
    stop = -f.support(direction) if stop is None else stop
    best = math.inf
    for t in scene.tubes:
        rel = t.points - f.center
        ax = rel @ direction
        sel = (ax <= stop) & (ax >= -length)
        if not sel.any():
            continue
        lat = np.linalg.norm(rel[sel] - np.outer(ax[sel], direction), axis=1) - t.radius
        best = min(best, float(lat.min()))
    return best


def approach_label(f: Fruit, scene: Scene, radius: float = EE_RADIUS_M) -> tuple[str, dict[str, float]]:
    """front if its sweep is free, else the free side, else blocked.

    When both sides are free the side with the wider gap up to the fruit's centre plane wins (the side away
    from a peduncle that crosses the fruit's face), then the wider gap up to the surface, then left.
    """
    dirs = approach_directions(f)
    gaps = {k: clearance(f, d, scene) for k, d in dirs.items()}
    if gaps["front"] > radius:
        label = "front"
    else:
        free = [k for k in ("left", "right") if gaps[k] > radius]
        if len(free) == 2:
            deep = {k: clearance(f, dirs[k], scene, stop=0.0) for k in free}
            free.sort(key=lambda k: (-deep[k], -gaps[k]))
        label = free[0] if free else "blocked"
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


def fruit_label(f: Fruit, scene: Scene, intr: CameraIntrinsics, visible_px: int, fruit_id: int) -> FruitLabel:
    phi, theta = phi_theta_from_axis(f.axis)
    approach, gaps = approach_label(f, scene)
    cat, alpha = category(f)
    full = silhouette_area(f, intr)
    a, b, c = f.semi_axes
    return FruitLabel(
        fruit_id=fruit_id, center=tuple(float(x) for x in f.center), semi_axes=(a, b, c),
        growth_axis=tuple(float(x) for x in f.axis), phi_deg=phi, theta_deg=theta, approach=approach,
        category=cat, visible_fraction=min(1.0, visible_px / full) if full else 0.0,
        distance_m=float(np.linalg.norm(f.center)), radius_m=float((a * b * c) ** (1 / 3)),
        fruit_type=f.fruit_type, ripeness=f.ripeness, clearance_m=gaps, peduncle_angle_deg=alpha)
