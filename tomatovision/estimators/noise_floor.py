"""Noise floor of fruit-centre estimation: the Cramér–Rao bound under the depth-noise model.

The fruit's true surface is the ellipsoid of its :class:`~tomatovision.labels.FruitLabel` (centre, semi-axes,
growth axis), known in shape up to an unknown scale ``s`` (so the size is estimated too, as sphere fits do).
Each visible pixel measures the depth ``z`` along its ray ``r = ((u - cx)/fx, (v - cy)/fy, 1)`` with Gaussian
noise ``sigma_z(z)`` (:meth:`DepthNoiseModel.sigma_z`), independent between pixels. With ``n = M q`` the
(unnormalised) surface normal at the hit point (``q`` = hit - centre, ``q^T M q = s^2``) the derivatives are

    dz/dc = n / (n . r),        dz/ds = s / (n . r)          (implicit differentiation of q^T M q = s^2)

and the Fisher information is ``J = sum_i g_i g_i^T / sigma_i^2`` with ``g_i = (dz/dc, dz/ds)``. The bound on
the centre is ``CRB_rmse = sqrt(trace((J^-1)[:3, :3]))``; the median error equivalent is the median of
``|e|`` for ``e ~ N(0, (J^-1)[:3, :3])``. Real stereo noise is spatially correlated, so the bound is optimistic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..camera import CameraIntrinsics
from ..conventions import normalise_axis
from ..geometry import nearer_root, quadric_matrix
from ..labels import FruitLabel
from ..depth_noise import DepthNoiseModel


@dataclass
class SurfaceHits:
    """Per-pixel first intersection of the camera rays with an ellipsoid (depth 0 / normal 0 where missed)."""

    mask: np.ndarray  # (H, W) bool
    depth: np.ndarray  # (H, W) float64 metres along z
    normals: np.ndarray  # (H, W, 3) outward unit normals
    rays: np.ndarray  # (H, W, 3) unit-z rays

    @property
    def cos_incidence(self) -> np.ndarray:
        """|cos| of the angle between the ray and the normal (0 where missed)."""
        r = self.rays / np.linalg.norm(self.rays, axis=-1, keepdims=True)
        return np.abs((r * self.normals).sum(-1))


@dataclass
class NoiseFloor:
    """CRB of the centre error (mm): RMSE, median-error equivalent, pixels used; per-axis SDs and size SD."""

    rmse_mm: float
    median_mm: float
    n_pixels: int
    ok: bool = True
    reason: str = ""
    sd_xyz_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sd_scale: float = 0.0  # SD of the relative scale s (dimensionless)


def transverse_basis(axis) -> np.ndarray:
    """Rotation whose columns are the growth axis and two transverse axes (deterministic choice).

    The label does not say how the fruit is rolled about its growth axis; we take the second axis
    horizontal in the camera frame (perpendicular to the axis and to y), which only matters when the two
    transverse semi-axes differ (a few % for the synthetic fruit).
    """
    a = normalise_axis(axis)
    t = _cross(a, np.array([0.0, 1.0, 0.0]))
    if np.linalg.norm(t) < 1e-9:
        t = _cross(a, np.array([1.0, 0.0, 0.0]))
    t /= np.linalg.norm(t)
    return np.stack([a, t, _cross(a, t)], -1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same products and differences (without its general-shape overhead)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def ellipsoid_quadric(semi_axes, axis) -> np.ndarray:
    """M with (p - c)^T M (p - c) = 1 on the ellipsoid (semi_axes[0] along ``axis``)."""
    return quadric_matrix(transverse_basis(axis), semi_axes)


def ray_ellipsoid(center, semi_axes, axis, intrinsics: CameraIntrinsics) -> SurfaceHits:
    """Analytic depth map of an ellipsoid: nearest ray intersection for every pixel centre."""
    c = np.asarray(center, float)
    m = ellipsoid_quadric(semi_axes, axis)
    d = intrinsics.rays().astype(np.float64)
    a = np.einsum("hwi,ij,hwj->hw", d, m, d)
    b = d @ (m @ c)
    cc = float(c @ m @ c - 1.0)
    t, hit = nearer_root(a, b, cc)
    t = np.where(hit, t, 0.0)
    hit &= t > 0
    z = np.where(hit, t, 0.0)
    n = ((z[..., None] * d) - c) @ m  # M symmetric
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
    n[~hit] = 0.0
    return SurfaceHits(hit, z, n, d)


def fisher_information(center, semi_axes, axis, intrinsics: CameraIntrinsics, noise: DepthNoiseModel,
                       sel: np.ndarray, hits: SurfaceHits | None = None) -> np.ndarray:
    """4x4 Fisher information of (c_x, c_y, c_z, s) from the pixels ``sel`` of the ellipsoid's depth map
    (``hits``: that depth map, when the caller has it)."""
    if hits is None:
        hits = ray_ellipsoid(center, semi_axes, axis, intrinsics)
    sel = sel & hits.mask
    r = hits.rays[sel]
    z = hits.depth[sel]
    c = np.asarray(center, float)
    m = ellipsoid_quadric(semi_axes, axis)
    n = (z[:, None] * r - c) @ m
    nr = (n * r).sum(-1)
    g = np.concatenate([n / nr[:, None], 1.0 / nr[:, None]], axis=1)  # s = 1 at the truth
    w = 1.0 / np.square(noise.sigma_z(z))
    return (g * w[:, None]).T @ g


def noise_floor(label: FruitLabel, intrinsics: CameraIntrinsics, noise: DepthNoiseModel,
                mask: np.ndarray | None = None, *, exclude_holes: bool = True, n_samples: int = 20000,
                seed: int = 0) -> NoiseFloor:
    """Cramér–Rao bound (mm) of the fruit-centre error under ``noise``, from its visible pixels.

    mask: the visible pixels to use (e.g. the fruit instance mask & valid depth); default every pixel the
        ellipsoid covers. exclude_holes: also drop pixels the noise model returns no depth for (z outside
        [min_z, max_z], |cos incidence| < grazing_cos). The median equivalent is sampled with ``seed``.
    """
    h, w = intrinsics.height, intrinsics.width
    hits = ray_ellipsoid(label.center, label.semi_axes, label.growth_axis, intrinsics)
    sel = hits.mask.copy()
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != (h, w):
            raise ValueError(f"mask must be ({h}, {w}), got {mask.shape}")
        sel &= mask
    if exclude_holes:
        z = hits.depth
        sel &= (z >= noise.min_z) & (z <= noise.max_z) & (hits.cos_incidence >= noise.grazing_cos)
    n_px = int(sel.sum())
    if n_px < 4:
        return NoiseFloor(0.0, 0.0, n_px, False, f"{n_px} usable pixels (< 4): the bound is undefined")
    if noise.ideal:
        return NoiseFloor(0.0, 0.0, n_px, True, "ideal sensor (sigma_z = 0)")
    fim = fisher_information(label.center, label.semi_axes, label.growth_axis, intrinsics, noise, sel, hits)
    if not np.all(np.isfinite(fim)) or np.linalg.cond(fim) > 1e14:
        return NoiseFloor(0.0, 0.0, n_px, False, "Fisher information is singular (centre not identifiable)")
    cov = np.linalg.inv(fim)
    cc = 0.5 * (cov[:3, :3] + cov[:3, :3].T)
    rmse = 1000.0 * math.sqrt(float(np.trace(cc)))
    rng = np.random.default_rng(seed)
    e = rng.multivariate_normal(np.zeros(3), cc, size=n_samples, method="eigh")
    med = 1000.0 * float(np.median(np.linalg.norm(e, axis=1)))
    sd = tuple(1000.0 * math.sqrt(max(float(x), 0.0)) for x in np.diag(cc))
    return NoiseFloor(rmse, med, n_px, True, "", sd, math.sqrt(max(float(cov[3, 3]), 0.0)))
