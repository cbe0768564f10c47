"""Exact perspective geometry of an ellipsoidal fruit: its image outline (a conic) and ray–surface depths.

Used by the fast mode of the simulation (no rendering): the fruit ``(p - c)^T M (p - c) = 1`` in the camera
frame is seen along the rays ``d = K^-1 (u, v, 1)``; a ray meets the surface where the discriminant
``(d^T M c)^2 - (d^T M d)(c^T M c - 1)`` is >= 0, so the silhouette is the conic
``x^T K^-T A K^-1 x >= 0`` with ``A = M c c^T M - (c^T M c - 1) M`` -- an exact ellipse, whose centre is the
silhouette's moment centroid and whose major-axis end points are the feature points P1, P2 of the
hybrid-visual-servo paper (sec. 2.3). Depth along a ray is the first intersection ``t = (d^T M c - sqrt(disc))
/ d^T M d`` (``d_z = 1``, so t is z).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..camera import CameraIntrinsics
from ..geometry import nearer_root

GOLDEN = math.pi * (3.0 - math.sqrt(5.0))


_SUNFLOWER: dict[tuple[int, float], np.ndarray] = {}
_KINV: dict[CameraIntrinsics, np.ndarray] = {}


def sunflower(n: int, radius: float = 0.96) -> np.ndarray:
    """n points (n, 2) spread uniformly by area over a disk of ``radius`` (Vogel's sunflower pattern); cached."""
    key = (int(n), float(radius))
    if key not in _SUNFLOWER:
        i = np.arange(n) + 0.5
        r = radius * np.sqrt(i / n)
        a = i * GOLDEN
        _SUNFLOWER[key] = np.stack([r * np.cos(a), r * np.sin(a)], -1)
    return _SUNFLOWER[key]


def unit_circle(n: int) -> np.ndarray:
    """n points (n, 2) on the unit circle (cached through :func:`sunflower`'s cache key space)."""
    key = (int(n), -1.0)
    if key not in _SUNFLOWER:
        a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        _SUNFLOWER[key] = np.stack([np.cos(a), np.sin(a)], -1)
    return _SUNFLOWER[key]


def _kinv(intr: CameraIntrinsics) -> np.ndarray:
    if intr not in _KINV:
        _KINV[intr] = np.linalg.inv(intr.K)
    return _KINV[intr]


@dataclass
class Outline:
    """Image ellipse of an ellipsoid: centre (u, v), semi-axes (major, minor) px, unit major direction."""

    center: np.ndarray
    semi: tuple[float, float]
    major: np.ndarray

    def points(self, unit: np.ndarray) -> np.ndarray:
        """Pixels of points given in the unit disk frame (..., 2): x along the major axis, y along the minor."""
        minor = np.array([-self.major[1], self.major[0]])
        return self.center + unit[..., :1] * self.semi[0] * self.major + unit[..., 1:2] * self.semi[1] * minor

    def bbox(self) -> tuple[float, float, float, float]:
        """Tight COCO xywh box on pixel edges of the ellipse (unclipped)."""
        a, b = self.semi
        c, s = self.major
        hu = math.sqrt((a * c) ** 2 + (b * s) ** 2)
        hv = math.sqrt((a * s) ** 2 + (b * c) ** 2)
        return (self.center[0] - hu + 0.5, self.center[1] - hv + 0.5, 2 * hu, 2 * hv)


def outline(center: np.ndarray, M: np.ndarray, intr: CameraIntrinsics) -> Outline | None:
    """The silhouette ellipse of the ellipsoid (c, M) in the camera frame; None if the camera is inside it or
    the fruit is not entirely in front of the camera (the outline is then not an ellipse)."""
    c = np.asarray(center, float)
    Mc = M @ c
    k = float(c @ Mc - 1.0)
    if k <= 0:
        return None
    A = np.outer(Mc, Mc) - k * M
    Kinv = _kinv(intr)
    C = -(Kinv.T @ A @ Kinv)  # inside: x^T C x <= 0
    a, b, cq = float(C[0, 0]), float(C[0, 1]), float(C[1, 1])
    det = a * cq - b * b
    if det <= 0:
        return None
    gx, gy = float(C[0, 2]), float(C[1, 2])
    x0 = np.array([(-cq * gx + b * gy) / det, (b * gx - a * gy) / det])  # solves Q x0 = -g
    f0 = float(gx * x0[0] + gy * x0[1] + C[2, 2])  # value of the conic at its centre
    mean, dev = 0.5 * (a + cq), math.hypot(0.5 * (a - cq), b)
    lo, hi = mean - dev, mean + dev  # eigenvalues of Q; the smaller one belongs to the major axis
    if f0 >= 0 or lo <= 0:
        return None
    if abs(b) > 1e-15 * max(abs(a), abs(cq)):
        major = np.array([b, lo - a])
    else:
        major = np.array([1.0, 0.0]) if a <= cq else np.array([0.0, 1.0])
    major /= math.hypot(*major)
    if major[1] < 0 or (major[1] == 0 and major[0] < 0):
        major = -major
    return Outline(x0, (math.sqrt(-f0 / lo), math.sqrt(-f0 / hi)), major)


def ray_depth(uv: np.ndarray, center: np.ndarray, M: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """z of the first ray–ellipsoid intersection for pixels uv (N, 2); NaN where the ray misses."""
    uv = np.atleast_2d(np.asarray(uv, float))
    d = np.stack([(uv[:, 0] - intr.cx) / intr.fx, (uv[:, 1] - intr.cy) / intr.fy, np.ones(len(uv))], -1)
    dM = d @ M
    a = (dM * d).sum(1)
    b = dM @ center
    cc = float(center @ M @ center - 1.0)
    t, met = nearer_root(a, b, cc)
    return np.where(met, t, np.nan)
