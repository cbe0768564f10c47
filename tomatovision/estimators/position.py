"""Fruit-centre position from an RGB-D frame (soft-gripper-faster-rcnn-sphere-fit.txt, sec. III.B).

Methods (all in the camera frame, metres):

* ``bbox-mean`` (paper): the mean of the valid points of the region after a consensus filter, moved back along
  its line of sight by the approximate radius ``r``. A depth camera sees only the front cap of the fruit: for a
  sphere sampled uniformly over its image disk the cap's mean lies ``r / 3`` behind the front point, so this
  correction overshoots the centre by about ``r / 3`` (the paper's method, kept as published).
* ``cap-mean`` (ours): the same mean moved back by ``2 r / 3``, which removes that bias for a sphere.
* ``sphere-lsq``: algebraic sphere fit (linear least squares) as the start, then geometric refinement with
  ``scipy.optimize.least_squares`` and a robust loss; optional radius prior (soft penalty, or fixed radius when
  ``prior_sigma_m == 0``). The paper tried this and found it sensitive to noise at range: the cap is a small,
  shallow patch, so centre depth and radius trade off; the prior breaks that tie.
* ``sphere-ransac``: RANSAC over 4-point minimal samples (seeded), then the same refinement on the inliers.

Consensus filter ("outlier measurements can be easily filtered out through consensus criterion"): open3d
statistical outlier removal, then 1-D clustering of depth by gaps (gap > max(4 mm, r/4, 4 sigma), sigma from
:func:`depth_noise_sigma`) keeping the cluster with the most points (the fruit, for a box around it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..frame import RGBDFrame
from ..instances import mask_bbox
from .plausibility import (RADIUS_AGREEMENT, TOMATO_RADIUS_M, coverage_reason, inscribed_ellipse, no_depth_hint,
                           radius_reason, range_reason)
from .pointcloud import box_mask, remove_outliers

METHODS = ("bbox-mean", "cap-mean", "sphere-lsq", "sphere-ransac")
REGIONS = ("mask", "box")
MIN_POINTS = 10
FIT_POINTS = 600  # points a sphere fit uses at most (estimate_position's fit_points)
CAP_MEDIAN = 1.0 - math.sqrt(0.5)  # median depth of a sphere's visible cap, behind the front point, in radii


@dataclass
class PositionEstimate:
    """Estimated fruit centre (x, y, z) metres and radius; ``center`` is None when ok is False."""

    center: tuple[float, float, float] | None
    radius_m: float
    n_points: int  # valid points in the region
    n_inliers: int  # points the estimate used / explains (consensus set, or |residual| <= 3 sigma)
    ok: bool
    reason: str
    method: str
    region: str
    truncated: bool = False  # the region touches the image border (box radius less reliable)
    extra: dict = field(default_factory=dict)


def _fail(method, region, reason, n=0, truncated=False) -> PositionEstimate:
    return PositionEstimate(None, 0.0, n, 0, False, reason, method, region, truncated)


def box_radius(bbox, z: float, intrinsics, shape) -> tuple[float, bool]:
    """Approximate radius (m) from a COCO box at median cap depth ``z``: r = k (z + 0.707 r), k = 0.5 mean(w/fx, h/fy).

    Box sides on the image border are ignored when the other side is not (a cut fruit); returns (r, truncated).
    """
    x, y, w, h = (float(t) for t in bbox)
    cut_x = x <= 0 or x + w >= shape[1]
    cut_y = y <= 0 or y + h >= shape[0]
    kx, ky = w / intrinsics.fx, h / intrinsics.fy
    if cut_x and not cut_y:
        k = 0.5 * ky
    elif cut_y and not cut_x:
        k = 0.5 * kx
    elif cut_x and cut_y:
        k = 0.5 * max(kx, ky)
    else:
        k = 0.25 * (kx + ky)
    k = min(k, 0.9)
    return k * z / (1.0 - math.sqrt(0.5) * k), bool(cut_x or cut_y)


def depth_noise_sigma(depth: np.ndarray, region: np.ndarray) -> float:
    """Robust per-pixel depth-noise SD (m) in a region from horizontal second differences (model-free).

    ``d2 = z[v, u] - (z[v, u-1] + z[v, u+1]) / 2`` has SD ``sqrt(1.5) sigma`` for white noise; the surface's own
    curvature adds ~ (pixel footprint)^2 / R, negligible for a fruit. Returns 0.0 with fewer than 10 triples.
    """
    z = np.asarray(depth, dtype=np.float64)
    ok = np.asarray(region, bool) & (z > 0)
    trip = ok[:, 1:-1] & ok[:, :-2] & ok[:, 2:]
    if trip.sum() < 10:
        return 0.0
    d2 = (z[:, 1:-1] - 0.5 * (z[:, :-2] + z[:, 2:]))[trip]
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(1.5))


def depth_consensus(z: np.ndarray, gap: float) -> np.ndarray:
    """Boolean keep-mask of the largest cluster of depths separated by jumps larger than ``gap``."""
    order = np.argsort(z)
    zs = z[order]
    breaks = np.nonzero(np.diff(zs) > gap)[0]
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks + 1, [len(zs)]])
    k = int(np.argmax(ends - starts))
    keep = np.zeros(len(z), bool)
    keep[order[starts[k]:ends[k]]] = True
    return keep


def algebraic_sphere(p: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Linear least-squares sphere |p|^2 + D.p + G = 0 (centred for conditioning); None when degenerate."""
    if len(p) < 4:
        return None
    mu = p.mean(0)
    q = p - mu
    a = np.c_[q, np.ones(len(q))]
    b = -(q * q).sum(1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    if np.linalg.matrix_rank(a) < 4:
        return None
    c = -0.5 * sol[:3]
    r2 = float(c @ c - sol[3])
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return c + mu, math.sqrt(r2)


def unit_z_rays(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points' pixel rays scaled to z = 1 and their squared lengths (what the ray residuals reuse)."""
    d = p / p[:, 2:3]
    return d, (d * d).sum(1)


def sphere_residuals(p: np.ndarray, c: np.ndarray, r: float, kind: str = "ray", rays=None) -> np.ndarray:
    """Residuals of points to a sphere: ``normal`` = |p - c| - r; ``ray`` = z_obs - z of the sphere's front
    intersection with the point's pixel ray (rays that miss get the smooth penalty of a closest approach).

    ``ray`` is the depth error along each pixel's ray, the sensor's noise direction, so its least-squares fit is
    the maximum-likelihood fit under per-pixel depth noise; ``normal`` is biased when the noise is along the rays.
    """
    if kind == "normal":
        return np.linalg.norm(p - c, axis=1) - r
    z = p[:, 2]
    d, qa = unit_z_rays(p) if rays is None else rays
    qb = d @ c
    qc = float(c @ c - r * r)
    disc = qb * qb - qa * qc
    t0 = qb / qa
    sq = np.sqrt(np.abs(disc)) / qa
    return np.where(disc >= 0, z - (t0 - sq), np.sqrt((z - t0) ** 2 + sq * sq) + sq)


def sphere_jacobian(p: np.ndarray, c: np.ndarray, r: float, kind: str = "ray", rays=None) -> np.ndarray:
    """(N, 4) derivatives of :func:`sphere_residuals` with respect to (cx, cy, cz, r), in closed form.

    ``normal``: d/dc = -(p - c) / |p - c|, d/dr = -1. ``ray`` (front intersection t = (qb - sqrt(D)) / qa with
    qa = d.d, qb = d.c, D = qb^2 - qa (c.c - r^2)): a hit gives d/dc = -d / qa + (qb d - qa c) / (qa sqrt(D)) and
    d/dr = r / sqrt(D); a miss, residual sqrt(A^2 + B^2) + B with A = z - qb / qa and B = sqrt(-D) / qa, the
    chain rule through A and B. ``D`` is kept away from 0, where the front intersection has an infinite slope.
    """
    c = np.asarray(c, float)
    if kind == "normal":
        v = p - c
        n = np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
        return np.c_[-v / n, -np.ones(len(p))]
    z = p[:, 2]
    d, qa = unit_z_rays(p) if rays is None else rays
    qb = d @ c
    disc = qb * qb - qa * float(c @ c - r * r)
    root = np.sqrt(np.maximum(np.abs(disc), 1e-12))
    g = qb[:, None] * d - qa[:, None] * c  # d(D)/dc / 2
    hit = disc >= 0
    jc = np.where(hit[:, None], -d / qa[:, None] + g / (qa * root)[:, None], 0.0)
    jr = np.where(hit, r / root, 0.0)
    if not hit.all():
        a = z - qb / qa
        b = root / qa
        hyp = np.maximum(np.hypot(a, b), 1e-12)
        da = -d / qa[:, None]
        db = -g / (qa * root)[:, None]  # B = sqrt(-D) / qa
        dbr = -r / root
        miss = ~hit
        jc[miss] = ((a[:, None] * da + b[:, None] * db) / hyp[:, None] + db)[miss]
        jr[miss] = (b * dbr / hyp + dbr)[miss]
    return np.c_[jc, jr]


ROBUST_LOSSES = ("linear", "soft_l1")


def _rho(s: np.ndarray, loss: str) -> tuple[np.ndarray, np.ndarray]:
    """scipy's robust loss rho(s) of s = (r / f)^2 and its derivative (the IRLS weight)."""
    if loss == "linear":
        return s, np.ones_like(s)
    q = np.sqrt(1.0 + s)
    return 2.0 * (q - 1.0), 1.0 / q


def robust_lm(fun, jac, x0: np.ndarray, loss: str = "soft_l1", f_scale: float = 1.0, *, max_iter: int = 100,
              xtol: float = 1e-8, ftol: float = 1e-8) -> np.ndarray:
    """Minimise scipy least_squares' cost ``0.5 f^2 sum rho((r / f)^2)`` by Levenberg-Marquardt on the
    iteratively reweighted normal equations (a few 4 x 4 solves instead of scipy's trust-region machinery:
    the same minimum, about ten times faster on a fruit's few hundred points)."""
    x = np.asarray(x0, float).copy()
    f2 = f_scale * f_scale

    def cost(r):
        return 0.5 * f2 * float(_rho(r * r / f2, loss)[0].sum())

    r = fun(x)
    c = cost(r)
    lam = 1e-3
    for _ in range(max_iter):
        j = jac(x)
        w = _rho(r * r / f2, loss)[1]
        jw = j * w[:, None]
        a = jw.T @ j
        g = jw.T @ r
        diag = np.maximum(np.diag(a), 1e-30)
        while True:
            try:
                step = -np.linalg.solve(a + lam * np.diag(diag), g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                if lam > 1e12:
                    return x
                continue
            xn = x + step
            rn = fun(xn)
            cn = cost(rn)
            if np.isfinite(cn) and cn <= c:
                x, r, c_old, c = xn, rn, c, cn
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 4.0
            if lam > 1e12:
                return x
        if np.linalg.norm(step) <= xtol * (xtol + np.linalg.norm(x)) or c_old - c <= ftol * c_old:  # scipy's tests
            return x
    return x


class _RayFit:
    """The ray residuals of one point set (:func:`sphere_residuals`) and their Jacobian
    (:func:`sphere_jacobian`) for a free centre and radius, sharing what the two have in common (the rays'
    products with the centre, the discriminant) and skipping the missed-ray branch when every ray hits: the
    same arithmetic, so the same numbers bit for bit, with about half the array operations."""

    def __init__(self, p: np.ndarray, rays):
        self.p, self.rays = p, rays
        self.z = p[:, 2]
        self.d, self.qa = rays
        self.nd = -self.d / self.qa[:, None]  # the hit derivative's constant part

    def residuals(self, x: np.ndarray):
        c, r = x[:3], x[3]
        d, qa, z = self.d, self.qa, self.z
        qb = d @ c
        qc = float(c @ c - r * r)
        disc = qb * qb - qa * qc
        t0 = qb / qa
        sq = np.sqrt(np.abs(disc)) / qa
        hit = disc >= 0
        every = bool(hit.all())
        res = z - (t0 - sq) if every else np.where(hit, z - (t0 - sq), np.sqrt((z - t0) ** 2 + sq * sq) + sq)
        return res, (c, r, qb, disc, hit, every)

    def jacobian(self, state) -> np.ndarray:
        c, r, qb, disc, hit, every = state
        d, qa = self.d, self.qa
        root = np.sqrt(np.maximum(np.abs(disc), 1e-12))
        g = qb[:, None] * d - qa[:, None] * c
        gq = g / (qa * root)[:, None]
        rr = r / root
        j = np.empty((len(qa), 4))
        j[:, :3] = self.nd + gq
        j[:, 3] = rr
        if not every:  # the rays that miss: sphere_jacobian's closest-approach branch on those rows only
            m = ~hit
            qam = qa[m]
            a = self.z[m] - qb[m] / qam
            b = root[m] / qam
            hyp = np.maximum(np.hypot(a, b), 1e-12)
            db, dbr = -gq[m], -rr[m]
            j[m, :3] = (a[:, None] * self.nd[m] + b[:, None] * db) / hyp[:, None] + db
            j[m, 3] = b * dbr / hyp + dbr
        return j


def _lm_ray(fit: _RayFit, x0: np.ndarray, loss: str, f_scale: float, start=None, *, max_iter: int = 100,
            xtol: float = 1e-8, ftol: float = 1e-8):
    """:func:`robust_lm` on a :class:`_RayFit` (step for step the same iterations and numbers); returns the
    minimum, its residuals and the fit's state there. ``start``: the residuals and state at ``x0``, if known."""
    x = np.asarray(x0, float).copy()
    f2 = f_scale * f_scale

    def cost(r):
        s = r * r / f2
        if loss == "linear":
            return 0.5 * f2 * float(s.sum()), None
        q = np.sqrt(1.0 + s)
        return 0.5 * f2 * float((2.0 * (q - 1.0)).sum()), q

    r, state = start if start is not None else fit.residuals(x)
    c, q = cost(r)
    lam = 1e-3
    for _ in range(max_iter):
        j = fit.jacobian(state)
        jw = j * (1.0 / q)[:, None] if q is not None else j * np.ones_like(r)[:, None]
        a = jw.T @ j
        g = jw.T @ r
        diag = np.maximum(np.diag(a), 1e-30)
        while True:
            try:
                step = -np.linalg.solve(a + lam * np.diag(diag), g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                if lam > 1e12:
                    return x, r, state
                continue
            xn = x + step
            rn, sn = fit.residuals(xn)
            cn, qn = cost(rn)
            if np.isfinite(cn) and cn <= c:
                x, r, state, q, c_old, c = xn, rn, sn, qn, c, cn
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 4.0
            if lam > 1e12:
                return x, r, state
        if np.linalg.norm(step) <= xtol * (xtol + np.linalg.norm(x)) or c_old - c <= ftol * c_old:
            return x, r, state
    return x, r, state


def refine_sphere(p: np.ndarray, c0: np.ndarray, r0: float, *, radius_prior: float | None = None,
                  prior_sigma_m: float = 0.003, residual: str = "ray", loss: str = "soft_l1",
                  f_scale_m: float | None = None) -> tuple[np.ndarray, float, float]:
    """Geometric sphere refinement (robust Levenberg-Marquardt, :func:`robust_lm`; scipy least_squares for other
    losses); returns (centre, radius, robust residual SD).

    With a radius prior the cost adds ``((r - r_prior) / prior_sigma_m)^2`` (in units of the residual SD);
    ``prior_sigma_m == 0`` fixes the radius at the prior.
    """
    fixed = radius_prior is not None and prior_sigma_m == 0
    rays = unit_z_rays(p) if residual == "ray" else None
    sig = max(1.4826 * float(np.median(np.abs(sphere_residuals(p, c0, r0, residual, rays)))), 2e-4)
    x0 = np.asarray(c0, float) if fixed else np.r_[c0, r0]

    def fun(x, sigma):
        c, r = (x, radius_prior) if fixed else (x[:3], x[3])
        res = sphere_residuals(p, c, r, residual, rays)
        if radius_prior is not None and not fixed:
            res = np.r_[res, sigma * (r - radius_prior) / prior_sigma_m]
        return res

    def jac(x, sigma):  # closed form (sphere_jacobian): no finite differences, 4-5x fewer residual evaluations
        c, r = (x, radius_prior) if fixed else (x[:3], x[3])
        j = sphere_jacobian(p, c, r, residual, rays)
        if fixed:
            return j[:, :3]
        if radius_prior is not None:
            j = np.r_[j, [[0.0, 0.0, 0.0, sigma / prior_sigma_m]]]
        return j

    if radius_prior is None and residual == "ray" and loss in ROBUST_LOSSES:  # the fused path: same numbers
        fit, x, start = _RayFit(p, rays), x0, None
        for _ in range(2):
            fs = f_scale_m if f_scale_m is not None else 3.0 * sig
            x, res, state = _lm_ray(fit, x, loss, fs, start)
            start = (res, state)  # without a prior the residuals do not depend on the scale
            sig = max(1.4826 * float(np.median(np.abs(res))), 1e-5)
        return np.asarray(x[:3], float), float(x[3]), sig
    x = x0
    for _ in range(2):  # second pass with the residual scale of the first
        fs = f_scale_m if f_scale_m is not None else 3.0 * sig
        if loss in ROBUST_LOSSES:
            x = robust_lm(lambda x: fun(x, sig), lambda x: jac(x, sig), x, loss, fs)
        else:
            x = least_squares(fun, x, jac=jac, args=(sig,), loss=loss, f_scale=fs, x_scale="jac", method="trf").x
        c, r = (x, radius_prior) if fixed else (x[:3], x[3])
        sig = max(1.4826 * float(np.median(np.abs(sphere_residuals(p, c, r, residual, rays)))), 1e-5)
    return np.asarray(c, float), float(r), sig


RANSAC_BATCH = 50  # hypotheses scored together (one (batch, N) residual array)


def _batch_residuals(p: np.ndarray, c: np.ndarray, r: np.ndarray, residual: str) -> np.ndarray:
    """(K, N) |residuals| of the points to K spheres (:func:`sphere_residuals`, vectorised over spheres)."""
    if residual == "normal":
        return np.abs(np.linalg.norm(p[None] - c[:, None], axis=2) - r[:, None])
    z = p[:, 2]
    d = p / z[:, None]
    qa = (d * d).sum(1)
    qb = c @ d.T
    qc = (c * c).sum(1) - r * r
    disc = qb * qb - qa * qc[:, None]
    t0 = qb / qa
    sq = np.sqrt(np.abs(disc)) / qa
    return np.abs(np.where(disc >= 0, z - (t0 - sq), np.sqrt((z - t0) ** 2 + sq * sq) + sq))


def ransac_sphere(p: np.ndarray, rng: np.random.Generator, threshold: float, iters: int,
                  radius_range: tuple[float, float], residual: str) -> tuple[np.ndarray, float, np.ndarray] | None:
    """RANSAC sphere from 4-point minimal samples (scored ``RANSAC_BATCH`` at a time, in draw order, with the
    adaptive stop for a 99 % chance of one all-inlier sample); (centre, radius, inlier mask) of the best or None."""
    n = len(p)
    best, best_count, best_cost = None, 0, np.inf
    need, done = iters, 0
    while done < min(need, iters):
        k = min(RANSAC_BATCH, iters - done)
        done += k
        s = p[np.array([rng.choice(n, 4, replace=False) for _ in range(k)])]  # (k, 4, 3)
        a = 2.0 * (s[:, 1:] - s[:, :1])
        b = (s[:, 1:] ** 2).sum(2) - (s[:, 0] ** 2).sum(1)[:, None]
        ok = np.abs(np.linalg.det(a)) >= 1e-12 * np.maximum(1.0, np.abs(a).max(axis=(1, 2)) ** 3)
        if not ok.any():
            continue
        c = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
        r = np.linalg.norm(s[ok, 0] - c, axis=1)
        good = (radius_range[0] <= r) & (r <= radius_range[1]) & (c[:, 2] > np.median(s[ok][:, :, 2], axis=1))
        if not good.any():
            continue
        c, r = c[good], r[good]
        res = _batch_residuals(p, c, r, residual)
        counts = (res <= threshold).sum(1)
        costs = np.minimum(res, threshold).sum(1)
        for j in range(len(c)):
            cnt, cost = int(counts[j]), float(costs[j])
            if cnt > best_count or (cnt == best_count and cost < best_cost):
                best, best_count, best_cost = (c[j], float(r[j]), res[j] <= threshold), cnt, cost
                w = cnt / n
                p4 = w ** 4  # chance that a minimal sample is all inliers
                need = 1 if w >= 1 else (iters if p4 < 1e-12 else int(math.ceil(math.log(0.01) / math.log1p(-p4))))
                need = max(need, 50)
    return best


def _implausible(frame, sel, region, mask, bbox, pu, pv, z_cons, r_est, apparent: bool) -> str:
    """Why the consensus points (pixels ``pu, pv``, median depth ``z_cons``) are not this fruit's surface."""
    intr = frame.intrinsics
    why = range_reason(z_cons, intr)
    if why:
        return why
    if region == "box" and bbox is not None:
        centre = inscribed_ellipse(bbox, sel.shape) & sel
        n_c = int(centre.sum())
        if n_c:
            hit = int(centre[pv, pu].sum())
            why = coverage_reason(hit, n_c, "of the box's central pixels are in its depth cluster")
            if why:
                return why + ": the cluster is not the fruit's surface"
        if mask is not None and mask.any():
            zm = np.asarray(frame.depth, float)[mask & sel]
            zm = zm[np.isfinite(zm) & (zm > 0)]
            if len(zm) >= MIN_POINTS:
                z_mask = float(np.median(zm))
                if abs(z_cons - z_mask) > max(2.0 * r_est, 0.02):
                    return (f"the box's depth cluster at {z_cons:.3f} m is not the mask's surface at "
                            f"{z_mask:.3f} m")
    if apparent:
        return radius_reason(r_est, "the apparent radius (box size at the measured depth)")
    return ""


@dataclass
class _Prepared:
    """A region's points after outlier removal, consensus and the plausibility checks (method-independent)."""

    pts: np.ndarray
    n_all: int
    truncated: bool
    r_est: float
    sigma: float
    bbox: tuple | None
    z_med: float  # median depth after outlier removal, before the consensus filter


@dataclass
class _Refusal:
    reason: str
    n: int = 0
    truncated: bool = False


def _prepare(frame: RGBDFrame, mask, bbox, region: str, radius_prior, outlier_removal: bool,
             max_points: int | None) -> _Prepared | _Refusal:
    """Points of the region and their checks, the part every method shares (so a caller's ``cache`` runs it
    once per fruit and region)."""
    shape = frame.depth.shape
    if mask is not None:
        mask = np.asarray(mask).astype(bool)
        if mask.shape != shape:
            return _Refusal(f"mask shape {mask.shape} != depth shape {shape}")
    if bbox is None and mask is not None and mask.any():
        bbox = mask_bbox(mask)
    if region == "mask":
        if mask is None:
            return _Refusal("region 'mask' needs a mask")
        sel = mask
    else:
        if bbox is None:
            return _Refusal("region 'box' needs a bbox (or a mask to take it from)")
        sel = box_mask(bbox, shape)
    if not sel.any():
        return _Refusal("empty region")
    truncated = bool(sel[0].any() or sel[-1].any() or sel[:, 0].any() or sel[:, -1].any())
    intr = frame.intrinsics
    depth = np.asarray(frame.depth, dtype=np.float64)
    valid = sel & np.isfinite(depth) & (depth > 0)
    pv, pu = np.nonzero(valid)
    pts = intr.backproject(np.stack([pu, pv], axis=-1), depth[pv, pu]).reshape(-1, 3)
    n_all = len(pts)
    if max_points and n_all > max_points:
        step = -(-n_all // max_points)
        pts, pu, pv = pts[::step], pu[::step], pv[::step]
    if n_all < MIN_POINTS:
        return _Refusal(f"{n_all} valid depth points in the region (< {MIN_POINTS})"
                     f"{no_depth_hint(intr)}", n_all, truncated)
    if region == "mask":  # refuse a fruit whose pixels mostly lack depth (plausibility.MIN_DEPTH_COVERAGE)
        why = coverage_reason(n_all, int(sel.sum()))
        if why:
            return _Refusal(why, n_all, truncated)

    if outlier_removal:
        keep_idx = remove_outliers(pts)
        pts, pu, pv = pts[keep_idx], pu[keep_idx], pv[keep_idx]
        if len(pts) < MIN_POINTS:
            return _Refusal(f"{len(pts)} points after outlier removal (< {MIN_POINTS})", n_all,
                         truncated)
    z_med = float(np.median(pts[:, 2]))
    if radius_prior is not None:
        if not (np.isfinite(radius_prior) and radius_prior > 0):
            raise ValueError(f"radius_prior must be a positive number of metres, got {radius_prior!r}")
        r_est = float(radius_prior)
    elif bbox is not None:
        r_est, _ = box_radius(bbox, z_med, intr, shape)
    else:
        r_est = 0.03
    sigma = depth_noise_sigma(frame.depth, sel)
    keep = depth_consensus(pts[:, 2], max(0.004, 0.25 * r_est, 4.0 * sigma))
    pts, pu, pv = pts[keep], pu[keep], pv[keep]
    if len(pts) < MIN_POINTS:
        return _Refusal(f"{len(pts)} points after the consensus filter (< {MIN_POINTS})", n_all,
                     truncated)
    z_cons = float(np.median(pts[:, 2]))
    if radius_prior is None and bbox is not None:
        r_est, _ = box_radius(bbox, z_cons, intr, shape)
    why = _implausible(frame, sel, region, mask, bbox, pu, pv, z_cons, r_est, radius_prior is None and bbox is not None)
    if why:
        return _Refusal(why, n_all, truncated)
    return _Prepared(pts, n_all, truncated, r_est, sigma, bbox, z_med)


def estimate_position(frame: RGBDFrame, *, mask: np.ndarray | None = None, bbox=None, method: str = "bbox-mean",
                      region: str = "mask", radius_prior: float | None = None, seed: int = 0,
                      prior_sigma_m: float = 0.003, outlier_removal: bool = True, residual: str = "ray",
                      loss: str = "soft_l1", f_scale_m: float | None = None, ransac_threshold_m: float | None = None,
                      ransac_iters: int = 500, radius_range: tuple[float, float] = TOMATO_RADIUS_M,
                      max_points: int | None = None, fit_points: int | None = FIT_POINTS,
                      cache: dict | None = None) -> PositionEstimate:
    """Centre of one fruit from the depth of ``frame`` (paper sec. III.B and sphere fits; see module doc).

    region: "mask" uses the pixels of ``mask``; "box" the COCO xywh ``bbox`` (default: the mask's tight box).
    radius_prior: fruit radius (m) if known; else the box gives one (:func:`box_radius`) for the mean methods.
    ransac_threshold_m: inlier band of sphere-ransac; default max(1 mm, 2.5 sigma) with sigma from
        :func:`depth_noise_sigma` of the region.
    residual: "ray" (depth error along the pixel ray, default) or "normal" (orthogonal distance) for the fits.
    max_points: thin a larger region to about that many points by a fixed pixel stride (deterministic;
        default None keeps every point, as the noise floor assumes).
    fit_points: the sphere fits (RANSAC and refinement) use about this many of the consensus points, taken by a
        fixed stride (their cost grows with the points; docs/evaluation.md measures that the error does not
        move); None fits all. The mean methods and every check always use all points.
    cache: a dict the caller keeps per fruit (same frame, mask and box): the method-independent part (points,
        outlier removal, consensus, checks) then runs once per region, not once per method.
    Returns ok=False with a reason (centre None), never NaN, for: an empty region; too few valid points; a mask
    whose pixels mostly lack depth; a box whose depth cluster does not cover the box's centre or is not the
    mask's surface; depth outside the camera's range; an apparent or fitted radius outside tomato sizes
    (``radius_range``, default plausibility.TOMATO_RADIUS_M) or a fit disagreeing with the apparent size by
    more than a factor 2; a fitted centre in front of the surface (tomatovision.estimators.plausibility).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if region not in REGIONS:
        raise ValueError(f"region must be one of {REGIONS}, got {region!r}")
    if residual not in ("ray", "normal"):
        raise ValueError(f"residual must be 'ray' or 'normal', got {residual!r}")
    key = (region, radius_prior, outlier_removal, max_points)
    prep = cache.get(key) if cache is not None else None
    if prep is None:
        prep = _prepare(frame, mask, bbox, region, radius_prior, outlier_removal, max_points)
        if cache is not None:
            cache[key] = prep
    if isinstance(prep, _Refusal):
        return _fail(method, region, prep.reason, prep.n, prep.truncated)
    pts, n_all, truncated, r_est, sigma = prep.pts, prep.n_all, prep.truncated, prep.r_est, prep.sigma
    bbox, z_med = prep.bbox, prep.z_med

    extra = {"radius_box_m": r_est, "noise_sigma_m": sigma}
    if method in ("bbox-mean", "cap-mean"):
        m = pts.mean(0)
        shift = r_est if method == "bbox-mean" else 2.0 * r_est / 3.0
        c = m + shift * m / np.linalg.norm(m)
        return PositionEstimate(tuple(float(t) for t in c), r_est, n_all, len(pts), True, "", method, region,
                              truncated, extra)

    all_pts = pts
    if fit_points and len(pts) > fit_points:
        pts = pts[:: -(-len(pts) // int(fit_points))]
    rng = np.random.default_rng(seed)
    thr = ransac_threshold_m if ransac_threshold_m is not None else max(0.001, 2.5 * sigma)
    if method == "sphere-ransac":
        lo, hi = radius_range
        if radius_prior is not None:
            lo, hi = max(lo, 0.5 * radius_prior), min(hi, 1.5 * radius_prior)
        best = ransac_sphere(all_pts, rng, thr, ransac_iters, (lo, hi), residual)  # scored on all the points
        if best is None:
            return _fail(method, region, "RANSAC found no plausible sphere", n_all, truncated)
        c0, r0, _ = best
        inl = np.abs(sphere_residuals(all_pts, c0, r0, residual)) <= thr  # the inliers among all the points
        fit_pts = all_pts[inl]
        if fit_points and len(fit_pts) > fit_points:
            fit_pts = fit_pts[:: -(-len(fit_pts) // int(fit_points))]
        if len(fit_pts) < MIN_POINTS:
            return _fail(method, region, f"RANSAC kept {len(fit_pts)} inliers (< {MIN_POINTS})", n_all, truncated)
    else:
        fit_pts = pts
        init = algebraic_sphere(pts)
        if init is None or not (radius_range[0] <= init[1] <= radius_range[1]) or init[0][2] <= z_med:
            m = pts.mean(0)
            init = (m + (2.0 * r_est / 3.0) * m / np.linalg.norm(m), r_est)
            extra["init"] = "cap-mean"
        else:
            extra["init"] = "algebraic"
        c0, r0 = init
    c, r, sig = refine_sphere(fit_pts, np.asarray(c0, float), float(r0), radius_prior=radius_prior,
                              prior_sigma_m=prior_sigma_m, residual=residual, loss=loss, f_scale_m=f_scale_m)
    if not (np.all(np.isfinite(c)) and math.isfinite(r)):
        return _fail(method, region, "sphere fit diverged", n_all, truncated)
    res = np.abs(sphere_residuals(all_pts, c, r, residual))
    n_in = int((res <= (thr if method == "sphere-ransac" else 3.0 * sig)).sum())
    extra["residual_sd_m"] = sig
    if not (radius_range[0] <= r <= radius_range[1]):
        out = _fail(method, region, f"fitted radius {r * 1000:.1f} mm outside [{radius_range[0] * 1000:g}, "
                    f"{radius_range[1] * 1000:g}] mm", n_all, truncated)
        out.extra = extra
        return out
    if radius_prior is None and bbox is not None and not truncated and \
            not (1 / RADIUS_AGREEMENT <= r / r_est <= RADIUS_AGREEMENT):
        out = _fail(method, region, f"fitted radius {r * 1000:.1f} mm disagrees with the apparent size "
                    f"({r_est * 1000:.1f} mm) by more than a factor {RADIUS_AGREEMENT:g}", n_all, truncated)
        out.extra = extra
        return out
    if c[2] <= float(np.median(all_pts[:, 2])):
        return _fail(method, region, "fitted centre in front of the measured surface", n_all, truncated)
    return PositionEstimate(tuple(float(t) for t in c), r, n_all, n_in, True, "", method, region, truncated, extra)
