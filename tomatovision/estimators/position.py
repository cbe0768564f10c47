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

import inspect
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


class _RayBatch:
    """The ray residuals (:func:`sphere_residuals`) and Jacobians (:func:`sphere_jacobian`) of several point sets,
    each with its own free centre and radius, their points concatenated: the element-wise arithmetic serves all
    the fits at once, while each fit's products and sums (its rays' dot products with its centre, its cost, its
    normal equations) are computed on its own rows by the same calls as for one fit alone, so a fit's numbers
    are its numbers alone bit for bit (and :func:`robust_lm`'s)."""

    def __init__(self, sets: list[np.ndarray]):
        p = np.concatenate(sets)
        d = p / p[:, 2:3]
        self._rows(np.array([len(s) for s in sets]), p[:, 2].copy(), d, (d * d).sum(1))

    def _rows(self, sizes: np.ndarray, z: np.ndarray, d: np.ndarray, qa: np.ndarray) -> None:
        self.sizes, self.z, self.d, self.qa = sizes, z, d, qa
        ends = np.cumsum(sizes)
        self.spans = [slice(int(e - n), int(e)) for e, n in zip(ends, sizes)]
        self.nd = -d / qa[:, None]  # the hit derivative's constant part

    def take(self, fits: np.ndarray) -> "_RayBatch":
        """The batch of the fits ``fits`` (indices), in that order."""
        sub = object.__new__(_RayBatch)
        rows = self.rows_of(fits)
        sub._rows(self.sizes[fits], self.z[rows], self.d[rows], self.qa[rows])
        return sub

    def rows_of(self, fits) -> np.ndarray:
        """The row indices of the fits ``fits``."""
        return np.concatenate([np.arange(self.spans[k].start, self.spans[k].stop) for k in fits])

    def spread(self, a: np.ndarray) -> np.ndarray:
        """Per-fit values (K,) or (K, n) onto the fits' rows (M,) or (M, n)."""
        return np.repeat(a, self.sizes, axis=0)

    def residuals(self, x: np.ndarray):
        """Residuals at the fits' (K, 4) centres and radii, and what the Jacobian reuses."""
        d, qa, z = self.d, self.qa, self.z
        qb = np.empty(len(z))
        qc = np.empty(len(x))
        for k, sl in enumerate(self.spans):
            c = x[k, :3]
            np.matmul(d[sl], c, out=qb[sl])
            qc[k] = float(c @ c - x[k, 3] * x[k, 3])
        disc = qb * qb - qa * self.spread(qc)
        t0 = qb / qa
        sq = np.sqrt(np.abs(disc)) / qa
        hit = disc >= 0
        res = z - (t0 - sq)
        if not hit.all():
            m = ~hit
            res[m] = np.sqrt((z[m] - t0[m]) ** 2 + sq[m] * sq[m]) + sq[m]
        return res, (qb, disc, hit)

    def jacobian(self, x: np.ndarray, state) -> np.ndarray:
        """(M, 4) derivatives at ``x`` from the state :meth:`residuals` returned there (sphere_jacobian's
        closed form)."""
        qb, disc, hit = state
        d, qa = self.d, self.qa
        root = np.sqrt(np.maximum(np.abs(disc), 1e-12))
        g = qb[:, None] * d - qa[:, None] * self.spread(x[:, :3])
        gq = g / (qa * root)[:, None]
        rr = self.spread(x[:, 3]) / root
        j = np.empty((len(qa), 4))
        j[:, :3] = self.nd + gq
        j[:, 3] = rr
        if not hit.all():  # the rays that miss: the closest-approach branch on those rows only
            m = ~hit
            qam = qa[m]
            a = self.z[m] - qb[m] / qam
            b = root[m] / qam
            hyp = np.maximum(np.hypot(a, b), 1e-12)
            db, dbr = -gq[m], -rr[m]
            j[m, :3] = (a[:, None] * self.nd[m] + b[:, None] * db) / hyp[:, None] + db
            j[m, 3] = b * dbr / hyp + dbr
        return j

    def cost(self, res: np.ndarray, f2: np.ndarray, loss: str):
        """Per-fit robust cost 0.5 f^2 sum rho((r / f)^2) and the IRLS weights rho' = 1 / sqrt(1 + s)."""
        s = res * res / self.spread(f2)
        if loss == "linear":
            rho, w = s, np.ones_like(s)
        else:
            q = np.sqrt(1.0 + s)
            rho, w = 2.0 * (q - 1.0), 1.0 / q
        return np.array([0.5 * f * float(rho[sl].sum()) for f, sl in zip(f2.tolist(), self.spans)]), w

    def normal_equations(self, j: np.ndarray, w: np.ndarray, res: np.ndarray):
        """Per fit, ``J^T W J`` (K, 4, 4) and ``J^T W r`` (K, 4)."""
        jw = j * w[:, None]
        a = np.empty((len(self.spans), 4, 4))
        g = np.empty((len(self.spans), 4))
        for k, sl in enumerate(self.spans):
            a[k] = jw[sl].T @ j[sl]
            g[k] = jw[sl].T @ res[sl]
        return a, g


def _solve_steps(a: np.ndarray, g: np.ndarray, lam: np.ndarray):
    """LM steps -(A + lam diag(A))^-1 g of K fits; a fit whose matrix is singular gets a NaN row."""
    m = a + lam[:, None, None] * (np.eye(4) * np.maximum(np.diagonal(a, axis1=1, axis2=2), 1e-30)[:, None, :])
    try:
        return -np.linalg.solve(m, g[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.full(g.shape, np.nan)
        for k in range(len(g)):
            try:
                out[k] = -np.linalg.solve(m[k], g[k])
            except np.linalg.LinAlgError:
                pass
        return out


def _lm_rays(batch: _RayBatch, x0: np.ndarray, loss: str, f_scale: np.ndarray, r_max: np.ndarray, *,
             max_iter: int = 100, xtol: float = 1e-8, ftol: float = 1e-8) -> np.ndarray:
    """:func:`robust_lm` for every fit of ``batch`` at once, each fit its own damping, steps and stop: the same
    iterations and numbers as alone. Returns the (K, 4) minima. A fit whose radius passes ``r_max`` stops there
    (it is running off to a plane, a refusal whatever its end)."""
    x = np.array(x0, float)
    todo = np.flatnonzero(x[:, 3] <= r_max)  # the fits still iterating; ``b`` holds their rows
    if not len(todo):
        return x
    b = batch if len(todo) == len(x) else batch.take(todo)
    f2, r_max = (np.asarray(f_scale, float) ** 2)[todo], np.asarray(r_max, float)[todo]
    res, state = b.residuals(x[todo])
    c, w = b.cost(res, f2, loss)
    lam = np.full(len(x), 1e-3)
    iters = np.zeros(len(x), int)
    while len(todo):
        a, g = b.normal_equations(b.jacobian(x[todo], state), w, res)
        lam_t = lam[todo]
        step = _solve_steps(a, g, lam_t)
        singular = ~np.isfinite(step).all(1)
        xn = x[todo] + np.where(singular[:, None], 0.0, step)
        rn, sn = b.residuals(xn)
        cn, wn = b.cost(rn, f2, loss)
        ok = ~singular & np.isfinite(cn) & (cn <= c)
        lam_t = np.where(ok, np.maximum(lam_t / 3.0, 1e-9), lam_t * np.where(singular, 10.0, 4.0))
        lam[todo] = lam_t
        x[todo[ok]] = xn[ok]
        if ok.all():
            res, state, w = rn, sn, wn
        else:  # keep the rejected fits' rows
            rows = b.spread(ok)
            res, w = np.where(rows, rn, res), np.where(rows, wn, w)
            state = tuple(np.where(rows, new, old) for new, old in zip(sn, state))
        c_old, c = c, np.where(ok, cn, c)
        iters[todo[ok]] += 1
        stop = lam_t > 1e12
        for i in np.flatnonzero(ok):  # robust_lm's tests (scipy's), with its norms
            k = todo[i]
            stop[i] |= bool(np.linalg.norm(step[i]) <= xtol * (xtol + np.linalg.norm(x[k]))
                            or c_old[i] - c[i] <= ftol * c_old[i] or iters[k] >= max_iter or x[k, 3] > r_max[i])
        if stop.any():
            keep = np.flatnonzero(~stop)
            todo, c, f2, r_max = todo[keep], c[keep], f2[keep], r_max[keep]
            if len(todo):
                rows = b.rows_of(keep)
                res, w, state = res[rows], w[rows], tuple(t[rows] for t in state)
                b = b.take(keep)
    return x


def _fit_medians(batch: _RayBatch, a: np.ndarray) -> np.ndarray:
    """The median of ``a`` over each fit's rows."""
    return np.array([np.median(a[sl]) for sl in batch.spans])


def refine_spheres_ray(sets: list[np.ndarray], x0: np.ndarray, loss: str = "soft_l1", f_scale_m: float | None = None,
                       r_max=np.inf) -> tuple[np.ndarray, np.ndarray]:
    """:func:`refine_sphere` (ray residuals, free radius, no prior, a loss of ``ROBUST_LOSSES``) of many point
    sets at once, one vectorised Levenberg-Marquardt iteration for all (:func:`_lm_rays`); ``x0`` (K, 4) the
    starts (centre, radius); a fit stops when its radius passes ``r_max`` (scalar or per fit). Returns the
    (K, 4) fits and their robust residual SDs."""
    batch = _RayBatch(sets)
    x = np.asarray(x0, float).reshape(-1, 4)
    r_max = np.broadcast_to(np.asarray(r_max, float), len(x))
    res, _ = batch.residuals(x)
    sig = np.maximum(1.4826 * _fit_medians(batch, np.abs(res)), 2e-4)
    for _ in range(2):  # second pass with the residual scale of the first
        fs = np.full(len(x), f_scale_m) if f_scale_m is not None else 3.0 * sig
        x = _lm_rays(batch, x, loss, fs, r_max)
        res, _ = batch.residuals(x)
        sig = np.maximum(1.4826 * _fit_medians(batch, np.abs(res)), 1e-5)
    return x, sig


def refine_sphere(p: np.ndarray, c0: np.ndarray, r0: float, *, radius_prior: float | None = None,
                  prior_sigma_m: float = 0.003, residual: str = "ray", loss: str = "soft_l1",
                  f_scale_m: float | None = None) -> tuple[np.ndarray, float, float]:
    """Geometric sphere refinement (robust Levenberg-Marquardt: :func:`refine_spheres_ray` for ray residuals
    without a prior, else :func:`robust_lm`; scipy least_squares for other losses); returns (centre, radius,
    robust residual SD).

    With a radius prior the cost adds ``((r - r_prior) / prior_sigma_m)^2`` (in units of the residual SD);
    ``prior_sigma_m == 0`` fixes the radius at the prior.
    """
    if radius_prior is None and residual == "ray" and loss in ROBUST_LOSSES:  # the batched path, one fit
        x, sd = refine_spheres_ray([p], np.r_[c0, r0][None], loss, f_scale_m)
        return np.asarray(x[0, :3], float), float(x[0, 3]), float(sd[0])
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


RAY_BLOCK = 1024  # points per block of the hypotheses' element-wise arithmetic (cache-sized)


def _batch_residuals(p: np.ndarray, c: np.ndarray, r: np.ndarray, residual: str) -> np.ndarray:
    """(K, N) |residuals| of the points to K spheres (:func:`sphere_residuals`, vectorised over spheres; the
    ray residuals computed in place, ``RAY_BLOCK`` points at a time: the same operations on each element)."""
    if residual == "normal":
        return np.abs(np.linalg.norm(p[None] - c[:, None], axis=2) - r[:, None])
    z = p[:, 2]
    d = p / z[:, None]
    qa = (d * d).sum(1)
    res = c @ d.T  # qb, then the residuals in its place
    qc = ((c * c).sum(1) - r * r)[:, None]
    for a in range(0, len(z), RAY_BLOCK):
        _ray_block(res[:, a:a + RAY_BLOCK], qa[a:a + RAY_BLOCK], z[a:a + RAY_BLOCK], qc)
    return res


def _ray_block(qb: np.ndarray, qa: np.ndarray, z: np.ndarray, qc: np.ndarray) -> None:
    """|z - front intersection| of a block (K, n) in place of its ``qb`` (:func:`sphere_residuals`' arithmetic)."""
    disc = qb * qb
    disc -= qa * qc
    t0 = np.divide(qb, qa, out=qb)
    sq = np.abs(disc)
    np.sqrt(sq, out=sq)
    sq /= qa
    miss = disc < 0
    far = None
    if miss.any():  # the closest-approach branch on the rays that miss only
        t0m, sqm = t0[miss], sq[miss]
        far = np.sqrt((np.broadcast_to(z, miss.shape)[miss] - t0m) ** 2 + sqm * sqm) + sqm
    t0 -= sq
    res = np.subtract(z, t0, out=t0)
    if far is not None:
        res[miss] = far
    np.abs(res, out=res)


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
    z_cons: float  # median depth of the consensus points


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
        keep_idx = remove_outliers(pts, pixels=np.stack([pu, pv], axis=1), intrinsics=intr)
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
    return _Prepared(pts, n_all, truncated, r_est, sigma, bbox, z_med, z_cons)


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
    :func:`estimate_positions` gives the same estimates for many fruits at once.
    """
    return estimate_positions([dict(locals())])[0]


def estimate_positions(requests: list[dict]) -> list[PositionEstimate]:
    """:func:`estimate_position` of many fruits, each request a dict of its arguments (``frame`` included, the
    rest defaulting as there): the same estimates, every sphere refinement among them solved together
    (:func:`refine_spheres_ray`: one vectorised iteration for a frame's fits instead of one per fit)."""
    for req in requests:  # a misspelt argument is an error, as in estimate_position, not silently a default
        unknown = sorted(set(req) - set(_DEFAULTS) - {"frame"})
        if unknown:
            raise TypeError(f"estimate_positions: unknown argument(s) {unknown}; known: frame, {sorted(_DEFAULTS)}")
    out: list = [_start(**{**_DEFAULTS, **req}) for req in requests]
    fits = [k for k, o in enumerate(out) if isinstance(o, _Fit)]
    groups: dict[tuple, list[int]] = {}  # the batchable fits, by the loss and scale they share
    for k in fits:
        if out[k].batched:
            groups.setdefault((out[k].args["loss"], out[k].args["f_scale_m"]), []).append(k)
    for (loss, f_scale_m), ks in groups.items():
        x, sd = refine_spheres_ray([out[k].fit_pts for k in ks], np.array([out[k].x0 for k in ks]), loss, f_scale_m,
                                   [runaway_radius(out[k].args["radius_range"]) for k in ks])
        for i, k in enumerate(ks):
            out[k] = _finish(out[k], x[i, :3], float(x[i, 3]), float(sd[i]))
    for k in fits:  # the others, one by one
        if isinstance(out[k], _Fit):
            a, f = out[k].args, out[k]
            c, r, sig = refine_sphere(f.fit_pts, f.x0[:3], float(f.x0[3]), radius_prior=a["radius_prior"],
                                      prior_sigma_m=a["prior_sigma_m"], residual=a["residual"], loss=a["loss"],
                                      f_scale_m=a["f_scale_m"])
            out[k] = _finish(f, c, r, sig)
    return out


def runaway_radius(radius_range) -> float:
    """A radius (m) past which a sphere fit is running off to a plane: 1 m (15x the largest tomato's), or 10x
    the range's top for a wider range; its refinement stops there (refused for its radius either way)."""
    return max(1.0, 10.0 * float(radius_range[1]))


@dataclass
class _Fit:
    """A sphere fit waiting for its refinement: its arguments, region, points and start (centre, radius)."""

    args: dict
    prep: _Prepared
    fit_pts: np.ndarray
    x0: np.ndarray
    threshold: float  # sphere-ransac's inlier band
    extra: dict

    @property
    def batched(self) -> bool:
        """Whether :func:`refine_spheres_ray` can refine it (ray residuals, no radius prior, a robust loss)."""
        a = self.args
        return a["radius_prior"] is None and a["residual"] == "ray" and a["loss"] in ROBUST_LOSSES


def _start(frame, *, mask, bbox, method, region, radius_prior, seed, outlier_removal, residual, ransac_threshold_m,
           ransac_iters, radius_range, max_points, fit_points, cache, **fit_args) -> PositionEstimate | _Fit:
    """An estimate up to the sphere refinement: the mean methods' answer, a refusal, or the :class:`_Fit`."""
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
    pts, r_est, sigma = prep.pts, prep.r_est, prep.sigma
    extra = {"radius_box_m": r_est, "noise_sigma_m": sigma}
    if method in ("bbox-mean", "cap-mean"):
        m = pts.mean(0)
        shift = r_est if method == "bbox-mean" else 2.0 * r_est / 3.0
        c = m + shift * m / np.linalg.norm(m)
        return PositionEstimate(tuple(float(t) for t in c), r_est, prep.n_all, len(pts), True, "", method, region,
                                prep.truncated, extra)
    args = {"method": method, "region": region, "radius_prior": radius_prior, "residual": residual,
            "radius_range": radius_range, **fit_args}
    thr = ransac_threshold_m if ransac_threshold_m is not None else max(0.001, 2.5 * sigma)
    if method == "sphere-ransac":
        start = _ransac_start(prep, np.random.default_rng(seed), thr, ransac_iters, radius_range, radius_prior,
                              residual, fit_points)
        if isinstance(start, str):
            return _fail(method, region, start, prep.n_all, prep.truncated)
        fit_pts, c0, r0 = start
    else:
        fit_pts = _thin(pts, fit_points)
        c0, r0, extra["init"] = _algebraic_start(fit_pts, r_est, radius_range, prep.z_med)
    return _Fit(args, prep, fit_pts, np.r_[c0, r0], thr, extra)


def _thin(p: np.ndarray, n: int | None) -> np.ndarray:
    """About ``n`` of the points by a fixed stride (all when ``n`` is None or more than there are)."""
    return p[:: -(-len(p) // int(n))] if n and len(p) > n else p


def _ransac_start(prep: _Prepared, rng, thr, iters, radius_range, radius_prior, residual, fit_points):
    """sphere-ransac's start: (its inliers among all the points, thinned; centre; radius), or why there is none."""
    lo, hi = radius_range
    if radius_prior is not None:
        lo, hi = max(lo, 0.5 * radius_prior), min(hi, 1.5 * radius_prior)
    best = ransac_sphere(prep.pts, rng, thr, iters, (lo, hi), residual)  # scored on all the points
    if best is None:
        return "RANSAC found no plausible sphere"
    c0, r0, _ = best
    inl = np.abs(sphere_residuals(prep.pts, c0, r0, residual)) <= thr  # the inliers among all the points
    fit_pts = _thin(prep.pts[inl], fit_points)
    if len(fit_pts) < MIN_POINTS:
        return f"RANSAC kept {len(fit_pts)} inliers (< {MIN_POINTS})"
    return fit_pts, c0, r0


def _algebraic_start(p: np.ndarray, r_est: float, radius_range, z_med: float):
    """sphere-lsq's start: the algebraic sphere when plausible, else the cap-mean centre with the box radius."""
    init = algebraic_sphere(p)
    if init is None or not (radius_range[0] <= init[1] <= radius_range[1]) or init[0][2] <= z_med:
        m = p.mean(0)
        return m + (2.0 * r_est / 3.0) * m / np.linalg.norm(m), r_est, "cap-mean"
    return init[0], init[1], "algebraic"


def _finish(fit: _Fit, c: np.ndarray, r: float, sig: float) -> PositionEstimate:
    """The refined sphere judged: finite, a tomato's radius, agreeing with the apparent size, behind the surface."""
    a, prep, extra = fit.args, fit.prep, fit.extra
    method, region, n_all, truncated, radius_range = a["method"], a["region"], prep.n_all, prep.truncated, \
        a["radius_range"]
    if not (np.all(np.isfinite(c)) and math.isfinite(r)):
        return _fail(method, region, "sphere fit diverged", n_all, truncated)
    res = np.abs(sphere_residuals(prep.pts, c, r, a["residual"]))
    n_in = int((res <= (fit.threshold if method == "sphere-ransac" else 3.0 * sig)).sum())
    extra["residual_sd_m"] = sig
    if not (radius_range[0] <= r <= radius_range[1]):
        out = _fail(method, region, f"fitted radius {r * 1000:.1f} mm outside [{radius_range[0] * 1000:g}, "
                    f"{radius_range[1] * 1000:g}] mm", n_all, truncated)
        out.extra = extra
        return out
    r_est = prep.r_est
    if a["radius_prior"] is None and prep.bbox is not None and not truncated and \
            not (1 / RADIUS_AGREEMENT <= r / r_est <= RADIUS_AGREEMENT):
        out = _fail(method, region, f"fitted radius {r * 1000:.1f} mm disagrees with the apparent size "
                    f"({r_est * 1000:.1f} mm) by more than a factor {RADIUS_AGREEMENT:g}", n_all, truncated)
        out.extra = extra
        return out
    if c[2] <= prep.z_cons:
        return _fail(method, region, "fitted centre in front of the measured surface", n_all, truncated)
    return PositionEstimate(tuple(float(t) for t in c), r, n_all, n_in, True, "", method, region, truncated, extra)


_DEFAULTS = {k: v.default for k, v in inspect.signature(estimate_position).parameters.items()
             if v.default is not inspect.Parameter.empty}
