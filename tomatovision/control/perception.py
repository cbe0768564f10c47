"""What the controllers see of the target: one ``Measurement`` per camera frame, from one of three sources.

* ``estimators`` on a rendered frame (render mode): the target's mask (ground-truth object ids of the render by
  default, or a model's prediction) goes through :func:`tomatovision.estimators.estimate_pose` (centroid, P1,
  P2, z1, z2, zc, phi, theta; eqs. (1), (2), (7) of the hybrid-visual-servo paper) and
  :func:`tomatovision.estimators.estimate_position` (3-D centre; sec. III.B of the soft-gripper paper).
* ``fast`` (no rendering): the same quantities computed from the exact silhouette of the fruit's ellipsoid
  (:mod:`.projection`) and depths drawn from the depth-noise model (:mod:`tomatovision.depth_noise`): the
  outline is sampled with ``n_samples`` area-uniform rays, each depth gets Gaussian noise
  ``sigma_z(z) * sqrt(n_samples / n_pixels)`` so that means and medians over the samples have the spread of
  the estimator's means over all ``n_pixels`` mask pixels; z1, z2 are the surface depths 4 px inside P1, P2
  with the noise of a 5x5 median (``1.2533 sigma_z / 5``); readings outside the sensor's [min_z, max_z] are
  holes. The centre is the estimator's mean-of-points plus radius shift (``bbox-mean`` or ``cap-mean``) with the
  radius from the box (:func:`tomatovision.estimators.position.box_radius`).
* ``oracle``: ground-truth features -- the projection of the true centre, the true phi and theta of the growth
  axis in the current camera frame, the true centre, and the noise-free median cap depth as zc.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..camera import CameraIntrinsics
from ..conventions import phi_theta_from_axis, wrap_axial_deg
from ..geometry import quadric_matrix
from ..depth_noise import DepthNoiseModel
from .projection import outline, ray_depth, sunflower, unit_circle

MIN_AREA_PX = 12.0  # smaller silhouettes are not detected (the generator's annotation threshold)
FAST_METHODS = ("bbox-mean", "cap-mean")


@dataclass
class Measurement:
    """Target features of one frame (camera frame; pixels, metres, degrees). ``ok`` False: not usable."""

    ok: bool
    reason: str = ""
    u: float = 0.0  # centroid (u, v), px
    v: float = 0.0
    zc: float = 0.0  # depth of the centroid region (m), the z_c of eq. (6)
    phi_deg: float = 0.0
    theta_deg: float = 0.0
    p1: tuple[float, float] | None = None
    p2: tuple[float, float] | None = None
    z1: float = 0.0
    z2: float = 0.0
    center: np.ndarray | None = None  # estimated 3-D centre (m) in the camera frame
    radius_m: float = 0.0
    area_px: float = 0.0
    truncated: bool = False
    source: str = ""
    extra: dict = field(default_factory=dict)


def _fail(reason: str, source: str) -> Measurement:
    return Measurement(False, reason, source=source)


def _phi_theta(p1, p2, z1, z2, zc, intr: CameraIntrinsics) -> tuple[float, float]:
    """phi by eq. (1) and theta by eq. (2) with the metric l (docs/conventions.md), P1 the lower point."""
    du, dv = p1[0] - p2[0], p1[1] - p2[1]
    phi = wrap_axial_deg(math.degrees(math.atan2(du, dv)))
    ell = zc * math.hypot(du / intr.fx, dv / intr.fy)
    return phi, math.degrees(math.atan2(z1 - z2, ell))


def fast_measurement(center: np.ndarray, rotation: np.ndarray, semi_axes, intr: CameraIntrinsics,
                     noise: DepthNoiseModel, rng: np.random.Generator | None, *, method: str = "cap-mean",
                     n_samples: int = 48, inset_px: float = 4.0, oracle: bool = False, leaf=None,
                     faults=None) -> Measurement:
    """Features of an ellipsoidal fruit (camera frame) without rendering; see the module doc.

    ``rng=None`` or ``oracle=True`` gives noise-free readings; ``oracle=True`` also replaces the estimates by
    the ground truth (centroid = projected centre, true phi/theta, true centre). Greenhouse conditions
    (:mod:`.greenhouse`, with ``rng``): ``leaf`` (centre, normal, radius in the camera frame) hides the samples
    behind it (the mask is what stays visible: centroid and feature points from it); ``faults``
    (``DepthFaults``) drops depth samples and mixes a feature point's depth with the background.
    """
    source = "oracle" if oracle else "fast"
    if method not in FAST_METHODS:
        raise ValueError(f"fast mode supports position methods {FAST_METHODS}, got {method!r}")
    c = np.asarray(center, float)
    M = quadric_matrix(rotation, semi_axes)
    ol = outline(c, M, intr) if c[2] > 0 else None
    if ol is None:
        return _fail("target behind or around the camera", source)
    W, H = intr.width, intr.height
    area = math.pi * ol.semi[0] * ol.semi[1]
    pix = ol.points(sunflower(n_samples))
    bx, by, bw, bh = ol.bbox()
    if bx >= 0 and by >= 0 and bx + bw <= W and by + bh <= H:  # entirely in the image
        n_in, truncated = n_samples, False
    else:
        inside = (pix[:, 0] > -0.5) & (pix[:, 0] < W - 0.5) & (pix[:, 1] > -0.5) & (pix[:, 1] < H - 0.5)
        n_in = int(inside.sum())
        truncated = n_in < n_samples
        if truncated:
            pix = pix[inside]
    leaf = None if (oracle or rng is None) else leaf
    faults = None if (oracle or rng is None) else faults
    occluded, z = False, None
    if leaf is not None:  # the samples a leaf hides are not on the mask
        z = ray_depth(pix, c, M, intr)
        vis = ~(_leaf_z(pix, leaf, intr) < z)
        if not vis.all():
            occluded, pix, z = True, pix[vis], z[vis]
            n_in = int(vis.sum())
    n_pix = area * n_in / n_samples
    if n_pix < MIN_AREA_PX or n_in < 3:
        return _fail("target occluded" if occluded else "target not in view", source)
    if z is None:
        z = ray_depth(pix, c, M, intr)
    ok = np.isfinite(z)
    if not ok.all():
        pix, z = pix[ok], z[ok]
    cen_mask = pix.mean(0)  # the visible mask's centroid (before depth holes: the mask is the colour image's)
    noisy = rng is not None and not oracle and not noise.ideal
    if noisy:
        k = noise.subpixel_px / (noise.fx * noise.baseline_m) * math.sqrt(len(z) / max(n_pix, len(z)))
        z = z + rng.standard_normal(len(z)) * (z * z * k)
    if not noise.ideal or faults is not None:
        valid = np.ones(len(z), bool) if noise.ideal else (z >= noise.min_z) & (z <= noise.max_z)
        if faults is not None and faults.hole_frac > 0:
            valid &= rng.random(len(z)) >= faults.hole_frac
        if valid.sum() < 3:
            return _fail("no valid depth on the target", source)
        if not valid.all():
            pix, z = pix[valid], z[valid]
    zc = float(np.median(z))

    # feature points: the ends of the outline's major axis; for a truncated outline, found on the clipped
    # outline as the estimator finds them on the mask contour (farthest from the centroid, nearest its mirror)
    if truncated or occluded:
        ring = np.clip(ol.points(unit_circle(64)), -0.5, [W - 0.5, H - 0.5])
        if occluded:  # the visible outline and the samples next to the leaf's edge
            ring = np.concatenate([ring[~(_leaf_z(ring, leaf, intr) < c[2])],  # rim rays: no fruit depth
                                   pix])
        cen = cen_mask if occluded else pix.mean(0)
        d1 = ring - cen
        p1 = ring[int(np.argmax((d1 * d1).sum(1)))]
        d2 = ring - (2 * cen - p1)
        p2 = ring[int(np.argmin((d2 * d2).sum(1)))]
    else:
        cen = ol.center
        p1, p2 = cen + ol.semi[0] * ol.major, cen - ol.semi[0] * ol.major
    if (p1[1], p1[0]) < (p2[1], p2[0]):
        p1, p2 = p2, p1
    # depth 4 px (then 5, 6, ... px) inside each feature point, toward the centroid
    steps = inset_px + np.arange(8.0)
    cand = []
    for p in (p1, p2):
        d = cen - p
        n = math.hypot(d[0], d[1])
        if n == 0:
            return _fail("feature points coincide with the centroid", source)
        cand.append(p + np.outer(np.minimum(steps, 0.6 * n), d / n))
    cand = np.concatenate(cand)
    zz = ray_depth(cand, c, M, intr)
    if leaf is not None:
        zz = np.where(_leaf_z(cand, leaf, intr) < zz, np.nan, zz)
    if faults is not None and faults.hole_frac > 0:
        zz = np.where(rng.random(len(zz)) < faults.hole_frac, np.nan, zz)
    zs = []
    for row in zz.reshape(2, -1):
        fin = np.flatnonzero(np.isfinite(row))
        if len(fin) == 0:
            return _fail("no depth near a feature point", source)
        val = float(row[fin[0]])
        if noisy:  # sigma_z of a 5x5 median
            val += float(rng.standard_normal()) * val * val * noise.subpixel_px / (noise.fx * noise.baseline_m) \
                * (1.2533 / 5.0)
        if faults is not None and faults.flying_prob > 0 and rng.uniform() < faults.flying_prob:
            val += float(rng.uniform(*faults.flying_m))  # mixed with what lies behind the rim
        zs.append(val)
    z1, z2 = zs
    if oracle:
        u, v = intr.project(c)
        phi, theta = phi_theta_from_axis(rotation[:, 0])
        return Measurement(True, "", float(u), float(v), zc, phi, theta, tuple(p1), tuple(p2), z1, z2, c.copy(),
                           float(np.prod(semi_axes) ** (1 / 3)), n_pix, truncated, source)

    pts = np.stack([(pix[:, 0] - intr.cx) / intr.fx * z, (pix[:, 1] - intr.cy) / intr.fy * z, z], -1)
    x0, y0 = max(bx, 0.0), max(by, 0.0)
    r_est, _ = _box_radius()((x0, y0, min(bx + bw, W) - x0, min(by + bh, H) - y0), zc, intr, (H, W))
    m = pts.mean(0)
    shift = r_est if method == "bbox-mean" else 2.0 * r_est / 3.0
    est = m + shift * m / math.sqrt(float(m @ m))
    phi, theta = _phi_theta(p1, p2, z1, z2, zc, intr)
    return Measurement(True, "", float(cen[0]), float(cen[1]), zc, phi, theta, tuple(p1), tuple(p2), z1, z2, est,
                       r_est, n_pix, truncated, source, {"occluded": True} if occluded else {})


def _leaf_z(pix: np.ndarray, leaf, intr: CameraIntrinsics) -> np.ndarray:
    """Depth at which the rays of pixels ``pix`` meet the leaf disc (inf: they miss it)."""
    from .greenhouse import leaf_depth

    d = np.stack([(pix[:, 0] - intr.cx) / intr.fx, (pix[:, 1] - intr.cy) / intr.fy, np.ones(len(pix))], -1)
    return leaf_depth(d, leaf)


def _box_radius():
    from ..estimators.position import box_radius

    return box_radius


def frame_measurement(frame, mask: np.ndarray | None, *, method: str = "cap-mean", region: str = "mask",
                      theta_mode: str = "metric", seed: int = 0) -> Measurement:
    """Features of the target from a rendered RGB-D frame and its mask, through the project's estimators."""
    from ..estimators import estimate_pose, estimate_position

    if mask is None or not np.asarray(mask).any():
        return _fail("target not detected", "estimators")
    mask = np.asarray(mask, bool)
    if mask.sum() < MIN_AREA_PX:
        return _fail("target not in view", "estimators")
    pose = estimate_pose(mask, frame.depth, frame.intrinsics, theta_mode=theta_mode)
    if not pose.ok:
        return _fail(f"pose: {pose.reason}", "estimators")
    pos = estimate_position(frame, mask=mask, method=method, region=region, seed=seed)
    if not pos.ok:
        return _fail(f"position: {pos.reason}", "estimators")
    return Measurement(True, "", pose.centroid[0], pose.centroid[1], pose.zc, pose.phi_deg, pose.theta_deg,
                       pose.p1, pose.p2, pose.z1, pose.z2, np.asarray(pos.center, float), pos.radius_m,
                       float(mask.sum()), bool(pose.truncated or pos.truncated), "estimators")
