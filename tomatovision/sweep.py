"""The end-effector sweep behind the approach label (docs/conventions.md): one definition, used by the
generator's labels (true stem centre lines) and by the ``sweep-3d`` estimator (observed stem points).

The end-effector, a cylinder of radius R, moves along a unit direction d toward the fruit centre c. It sweeps
the region of points p with axial offset ``(p - c) . d`` in [-length, stop] (stop = minus the fruit's extent
along d: up to the surface) and lateral distance from the axis below R. The *gap* of a direction is the
smallest lateral distance (minus the obstacle radius) of any obstacle point in that axial range; the direction
is free when its gap exceeds R.
"""
from __future__ import annotations

import math

import numpy as np

EE_RADIUS_M = 0.040
SWEEP_LENGTH_M = 0.25
DIRECTIONS = ("front", "left", "right")


def protocol(ee_radius_m: float = EE_RADIUS_M, sweep_length_m: float = SWEEP_LENGTH_M) -> dict:
    """The approach label's protocol (a dataset card's ``labels:``, recorded as ``info.label_protocol``)."""
    for name, v, lo, hi in (("ee_radius_m", ee_radius_m, 0.005, 0.2), ("sweep_length_m", sweep_length_m, 0.02, 2.0)):
        if not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise ValueError(f"label protocol {name} must be a number in [{lo}, {hi}] m, got {v!r}")
    return {"ee_radius_m": float(ee_radius_m), "sweep_length_m": float(sweep_length_m)}


def protocol_of(info: dict | None) -> dict:
    """The label protocol a dataset records (``info.label_protocol``); datasets without one used the defaults."""
    rec = (info or {}).get("label_protocol") or {}
    if not isinstance(rec, dict):
        raise ValueError(f"label protocol must be a mapping {{ee_radius_m, sweep_length_m}}, got {rec!r}")
    return protocol(rec.get("ee_radius_m", EE_RADIUS_M), rec.get("sweep_length_m", SWEEP_LENGTH_M))


def approach_directions(center) -> dict[str, np.ndarray]:
    """Unit motion directions: front along the line of sight, left/right horizontal across it.

    ``left`` is the motion of an end-effector that comes from the image's left side (toward +x).
    """
    c = np.asarray(center, float)
    los = c / np.linalg.norm(c)
    x = np.array([1.0, 0.0, 0.0])
    across = x - np.dot(x, los) * los
    across /= np.linalg.norm(across)
    return {"front": los, "left": across, "right": -across}


def gap(points: np.ndarray, center, direction: np.ndarray, stop: float, radii=0.0,
        length: float = SWEEP_LENGTH_M, k: int = 1) -> float:
    """The k-th smallest lateral gap (m) of ``points`` (N, 3) in the swept axial range [-length, stop]; inf if
    fewer points. k = 1 for exact geometry; a larger k ignores a few stray measured points."""
    if len(points) < k:
        return math.inf
    rel = np.asarray(points, float) - np.asarray(center, float)
    ax = rel @ direction
    sel = (ax <= stop) & (ax >= -length)
    if sel.sum() < k:
        return math.inf
    lat = np.linalg.norm(rel[sel] - np.outer(ax[sel], direction), axis=1) - np.broadcast_to(radii, ax.shape)[sel]
    return float(np.partition(lat, k - 1)[k - 1])


def decide(gaps: dict[str, float], deep_gaps: dict[str, float], radius: float = EE_RADIUS_M,
           allow_blocked: bool = True) -> str:
    """front if free; else the free side (both free: wider ``deep_gaps`` — the gap up to the fruit's centre
    plane — then wider gap, then left); else ``blocked`` (or, with allow_blocked=False, the widest gap)."""
    if gaps["front"] > radius:
        return "front"
    free = [k for k in ("left", "right") if gaps[k] > radius]
    if free:
        return sorted(free, key=lambda k: (-deep_gaps.get(k, gaps[k]), -gaps[k]))[0]
    if allow_blocked:
        return "blocked"
    return max(DIRECTIONS, key=lambda k: (gaps[k], k == "front"))
