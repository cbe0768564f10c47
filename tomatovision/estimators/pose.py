"""Fruit pose (polar angle phi, azimuth theta) from a mask and depth (hybrid-visual-servo-cherry-tomato.txt).

Paper estimator (sec. 2.3-2.4): centroid C from image moments; P1 = contour point farthest from C; Q = the
reflection of P1 through C; P2 = contour point nearest Q. Then P1 is re-ordered to be the lower point
(v1 >= v2; on a tie the one with larger u) and

    phi   = atan((u1 - u2) / (v1 - v2))                       eq. (1), wrapped to (-90, 90]
    theta = atan(d_e / l),  d_e = z1 - z2                     eq. (2) / (7)

with ``l`` chosen by ``theta_mode``: "metric" ``l = zc hypot((u1-u2)/fx, (v1-v2)/fy)`` (default), "eq7"
``l = zc |v1 - v2| / fy``, "eq2-pixels" ``l = |v1 - v2|`` (pixels, eq. (2) literally: d_e in metres over a
length in pixels, so theta collapses toward 0).

Robust reading (ours; the paper does not say): silhouette-edge depth is unreliable (flying pixels, grazing
holes), so z1, z2 are the median valid depth in a (2w+1)^2 window inside the eroded mask at P moved
``inset_px`` toward C (moving further in, 1 px at a time, until a window has valid depth); zc is the median
valid depth of the mask. ``endpoints="refined"`` (default) takes P1 as the mean of the contour points within
1 px of the largest distance on P1's side (and P2 likewise around the point nearest Q): on a pixel contour the
distance is flat near the vertex, and the literal argmax (``endpoints="paper"``) scatters phi by several degrees.

Why eq. (2) is biased, and the correction. The depth at the end points is the *surface* depth there, not the
depth of the axis end points. For a spheroid (semi-axes a along the axis, b across) tilted by theta, the
silhouette end points are grazing points at depths ``+-(a^2 - b^2) sin(theta) cos(theta) / h`` about the
centre with ``h = sqrt(a^2 cos^2 theta + b^2 sin^2 theta)`` the half length, so eq. (2) gives
``tan(theta_hat) = (a^2 - b^2) sin cos / h^2``: zero for a sphere and about 1/2 of theta for a 3:2 fruit.
Adding a surface offset does not help: an offset common to both ends cancels in d_e. ``theta_mode="spheroid"``
(ours) therefore fits a spheroid to the visible depth (:func:`fit_spheroid`) and reports phi and theta of its
axis (3-D, perspective-correct, docs/conventions.md); the eq. (1)/(2) values stay in ``phi_image_deg`` and
``theta_modes``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..camera import CameraIntrinsics
from ..conventions import normalise_axis, phi_theta_from_axis, wrap_axial_deg
from .plausibility import camera_range

THETA_MODES = ("metric", "eq7", "eq2-pixels", "spheroid", "conjugate")
ENDPOINTS = ("refined", "paper")
MIN_VALID_FRACTION = 0.5  # refuse a fruit whose mask has in-range depth on less than this share of its pixels
MIN_VALID_PX = 20  # ... or on fewer pixels than this


def depth_refusal(mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, *,
                  min_valid_fraction: float = MIN_VALID_FRACTION, min_valid_px: int = MIN_VALID_PX) -> str:
    """Why a fruit's depth is unusable for a pose ("" when it is usable): too few mask pixels with depth, or
    depth outside the camera model's range [min_z, max_z] (a reading there is not a measurement)."""
    n = int(mask.sum())
    has = mask & (depth > 0)
    rng = camera_range(intrinsics)
    ok = has if rng is None else has & (depth >= rng[0]) & (depth <= rng[1])
    n_ok = int(ok.sum())
    if n_ok >= max(min_valid_px, min_valid_fraction * n):
        return ""
    n_out = int(has.sum()) - n_ok
    if n_out > 0 and n_out >= n_ok:
        return (f"depth outside the {intrinsics.model} range [{rng[0]:g}, {rng[1]:g}] m on {n_out} of {n} mask "
                f"pixels (median {float(np.median(depth[has])):.3f} m)")
    return (f"too little valid depth: {n_ok} of {n} mask pixels ({100.0 * n_ok / max(n, 1):.0f} %; needs "
            f"{100 * min_valid_fraction:.0f} % and {min_valid_px})")


@dataclass
class PoseEstimate:
    """Pose of one fruit; angles in degrees (0.0 and ok=False when it cannot be estimated, never NaN)."""

    phi_deg: float
    theta_deg: float
    centroid: tuple[float, float] | None  # (u, v) from cv2.moments
    p1: tuple[float, float] | None  # lower feature point (v1 >= v2)
    p2: tuple[float, float] | None
    z1: float  # depth (m) read for P1 (inset, robust)
    z2: float
    zc: float  # median valid depth of the mask (m)
    l_m: float  # the l of eq. (2) for theta_mode (metres; pixels for "eq2-pixels"; metric l for "spheroid")
    ok: bool
    reason: str
    theta_mode: str = "metric"
    phi_image_deg: float = 0.0  # eq. (1) from P1, P2
    theta_modes: dict = field(default_factory=dict)  # eq. (2) theta for metric / eq7 / eq2-pixels
    axis: tuple[float, float, float] | None = None  # 3-D growth axis (spheroid mode)
    spheroid: dict | None = None  # fit details (spheroid mode): center, a, b, hypothesis, rms_m, n_points
    truncated: bool = False  # the mask touches the image border
    sample1: tuple[float, float] | None = None  # mean (u, v) of the pixels z1 was read from (inset from P1)
    sample2: tuple[float, float] | None = None


def largest_contour(mask: np.ndarray) -> tuple[np.ndarray | None, str]:
    """Largest external contour (N, 1, 2) int32 of a binary mask (by area, then length); (None, reason) if unusable."""
    m = np.asarray(mask)
    if m.ndim != 2 or m.size == 0:
        return None, f"mask must be a non-empty 2-D array, got shape {m.shape}"
    m = m.astype(bool)
    if not m.any():
        return None, "empty mask"
    cs, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return None, "no contour"
    c = max(cs, key=lambda k: (cv2.contourArea(k), len(k)))
    if len(c) < 5:
        return None, f"largest contour has {len(c)} points (< 5)"
    return c, ""


def _fail(reason: str, theta_mode: str, **kw) -> PoseEstimate:
    return PoseEstimate(0.0, 0.0, kw.pop("centroid", None), None, None, 0.0, 0.0, 0.0, 0.0, False, reason,
                      theta_mode, **kw)


def _vertex(pts: np.ndarray, key: np.ndarray, centre: np.ndarray, largest: bool, refined: bool,
            tol: float = 1.0) -> np.ndarray:
    """Contour point extremal in ``key`` (max if largest); refined: mean of those within ``tol`` px on its side."""
    i = int(np.argmax(key) if largest else np.argmin(key))
    if not refined:
        return pts[i]
    near = key >= key[i] - tol if largest else key <= key[i] + tol
    side = (pts - centre) @ (pts[i] - centre) > 0
    sel = near & side
    return pts[sel].mean(0) if sel.any() else pts[i]


def _sample_depth(depth_ok: np.ndarray, depth: np.ndarray, p: np.ndarray, c: np.ndarray, inset: float,
                  win: int) -> tuple[float, np.ndarray] | None:
    """Median valid depth in a window at p moved ``inset`` px toward c (further in until valid), and the mean
    (u, v) of the pixels used; None if no window on the way to 0.6 |c - p| has valid depth."""
    d = c - p
    dist = float(np.hypot(*d))
    if dist == 0:
        return None
    d = d / dist
    h, w = depth.shape
    k = float(inset)
    while k <= max(inset, 0.6 * dist):
        q = p + k * d
        u, v = int(round(q[0])), int(round(q[1]))
        r0, r1, c0, c1 = max(0, v - win), min(h, v + win + 1), max(0, u - win), min(w, u + win + 1)
        if r0 < r1 and c0 < c1:
            ok = depth_ok[r0:r1, c0:c1]
            if ok.any():
                vv, uu = np.nonzero(ok)
                return float(np.median(depth[r0:r1, c0:c1][ok])), np.array([c0 + uu.mean(), r0 + vv.mean()])
        k += 1.0
    return None


def estimate_pose(fruit_mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, *,
                  theta_mode: str = "metric", inset_px: float = 3, endpoints: str = "refined", window_px: int = 2,
                  erode_px: int = 1, max_points: int = 1500, peduncle_mask: np.ndarray | None = None,
                  other_fruits_mask: np.ndarray | None = None, conjugate_kwargs: dict | None = None,
                  calyx_mask: np.ndarray | None = None) -> PoseEstimate:
    """phi and theta of one fruit by eqs. (1), (2), (7) of hybrid-visual-servo-cherry-tomato.txt (see module doc).

    fruit_mask: bool (H, W); depth: float metres (H, W), 0 = invalid; theta_mode: "metric" | "eq7" |
    "eq2-pixels" (paper) | "spheroid" (ours: phi and theta of a fitted spheroid's axis) | "conjugate" (ours:
    silhouette moments + depth gradient, :mod:`.pose_conjugate`). peduncle_mask: bool (H, W), the fruit's
    peduncle (its own instance, or the peduncle pixels near it; :mod:`.pose_peduncle` takes the component
    nearest the fruit): in "conjugate" mode the point where it meets the fruit decides prolate vs oblate,
    steadies phi of near-round silhouettes and, back-projected with its depth, gives the tilt a prior.
    other_fruits_mask: bool (H, W), the other fruits' masks: a peduncle piece nearer one of them is not this
    fruit's (needed with a model's union of peduncles). calyx_mask: bool (H, W), the fruit's own calyx: where no
    peduncle is in reach, its centre stands in for the attachment (image direction only; "conjugate" mode).
    ok=False with a reason (never a made-up angle) for an empty mask, a contour of < 5 points, or depth on less
    than MIN_VALID_FRACTION of the mask (or MIN_VALID_PX pixels) inside the camera model's [min_z, max_z]
    (``intrinsics.model`` in ``CAMERA_MODELS``; readings outside it are treated as invalid).
    """
    if theta_mode not in THETA_MODES:
        raise ValueError(f"theta_mode must be one of {THETA_MODES}, got {theta_mode!r}")
    if endpoints not in ENDPOINTS:
        raise ValueError(f"endpoints must be one of {ENDPOINTS}, got {endpoints!r}")
    mask = np.asarray(fruit_mask).astype(bool)
    dep = np.asarray(depth, dtype=np.float64)
    if mask.ndim != 2 or dep.shape != mask.shape:
        return _fail(f"mask {mask.shape} and depth {dep.shape} must be the same 2-D shape", theta_mode)
    dep = np.where(np.isfinite(dep) & (dep > 0), dep, 0.0)
    rng = camera_range(intrinsics)
    contour, why = largest_contour(mask)
    if contour is None:
        return _fail(why, theta_mode)
    comp = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(comp, [contour], -1, 1, thickness=-1)
    comp = comp.astype(bool) & mask
    truncated = bool(comp[0].any() or comp[-1].any() or comp[:, 0].any() or comp[:, -1].any())
    mom = cv2.moments(comp.astype(np.uint8), binaryImage=True)
    if mom["m00"] <= 0:
        return _fail("mask has zero area", theta_mode, truncated=truncated)
    cen = np.array([mom["m10"] / mom["m00"], mom["m01"] / mom["m00"]])
    centroid = (float(cen[0]), float(cen[1]))
    pts = contour.reshape(-1, 2).astype(np.float64)
    refined = endpoints == "refined"
    p1 = _vertex(pts, np.hypot(*(pts - cen).T), cen, True, refined)
    q = 2 * cen - p1
    p2 = _vertex(pts, np.hypot(*(pts - q).T), cen, False, refined)
    if (p1[1], p1[0]) < (p2[1], p2[0]):
        p1, p2 = p2, p1
    du, dv = float(p1[0] - p2[0]), float(p1[1] - p2[1])
    if math.hypot(du, dv) < 1.0:
        return _fail("feature points P1 and P2 coincide", theta_mode, centroid=centroid, truncated=truncated)
    phi_img = wrap_axial_deg(math.degrees(math.atan2(du, dv)))

    refusal = depth_refusal(comp, dep, intrinsics)
    if refusal:
        return _fail(refusal, theta_mode, centroid=centroid, truncated=truncated)
    if rng is not None:  # out-of-range readings are not measurements
        dep = np.where((dep >= rng[0]) & (dep <= rng[1]), dep, 0.0)
    valid = comp & (dep > 0)
    zc = float(np.median(dep[valid]))
    k = 2 * int(erode_px) + 1
    inner = cv2.erode(comp.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)
    inner_ok = inner & (dep > 0)
    if not inner_ok.any():
        inner_ok = valid
    s1 = _sample_depth(inner_ok, dep, p1, cen, inset_px, window_px)
    s2 = _sample_depth(inner_ok, dep, p2, cen, inset_px, window_px)
    if s1 is None or s2 is None:
        if theta_mode != "conjugate":  # the conjugate fit does not read depth at the feature points
            return _fail("no valid depth near a feature point", theta_mode, centroid=centroid, truncated=truncated)
        s1 = s2 = (zc, tuple(cen))
    z1, z2 = s1[0], s2[0]
    d_e = z1 - z2
    ls = {"metric": zc * math.hypot(du / intrinsics.fx, dv / intrinsics.fy), "eq7": zc * abs(dv) / intrinsics.fy,
          "eq2-pixels": abs(dv)}
    thetas = {m: math.degrees(math.atan2(d_e, ls[m])) for m in ls}  # l >= 0; l = 0 gives +-90 (or 0)
    res = PoseEstimate(phi_img, thetas.get(theta_mode, thetas["metric"]), centroid, (float(p1[0]), float(p1[1])),
                     (float(p2[0]), float(p2[1])), z1, z2, zc, ls.get(theta_mode, ls["metric"]), True, "",
                     theta_mode, phi_img, thetas, truncated=truncated)
    res.sample1, res.sample2 = tuple(float(x) for x in s1[1]), tuple(float(x) for x in s2[1])
    if theta_mode in ("conjugate", "spheroid"):  # ours: phi and theta of a 3-D axis fitted to the depth
        if theta_mode == "conjugate":
            from .pose_conjugate import conjugate_axis
            from .pose_peduncle import attachment_point, calyx_point

            att = attachment_point(comp, peduncle_mask, other_fruits=other_fruits_mask, depth=dep,
                                   intrinsics=intrinsics)
            if att is None:  # no peduncle in reach: the calyx marks the same end of the axis
                att = calyx_point(comp, calyx_mask)
            fit = conjugate_axis(comp, dep, intrinsics, erode_px=erode_px,
                                 attachment=None if att is None else att["uv"],
                                 attachment_xyz=None if att is None else att["xyz"],
                                 attachment_source="peduncle" if att is None else att.get("source", "peduncle"),
                                 **(conjugate_kwargs or {}))
            why = "too few depth pixels for the fit"
            if fit is not None:
                fit["attachment"] = att
        else:
            fit = fit_spheroid(dep, comp, intrinsics, max_points=max_points, erode_px=erode_px)
            why = "spheroid fit failed"
        if fit is None:
            res.ok, res.reason, res.phi_deg, res.theta_deg = False, why, 0.0, 0.0
            return res
        res.axis = tuple(float(x) for x in fit["axis"])
        res.phi_deg, res.theta_deg = phi_theta_from_axis(fit["axis"])
        res.spheroid = {k: v for k, v in fit.items() if k != "axis"}
        if fit.get("ambiguous"):  # refused: the cues cannot tell prolate from oblate; the guess kept apart
            res.spheroid.update(guess_phi_deg=res.phi_deg, guess_theta_deg=res.theta_deg)
            res.ok, res.reason, res.phi_deg, res.theta_deg, res.axis = False, fit["ambiguous"], 0.0, 0.0, None
    return res


# ---- spheroid fit (theta_mode="spheroid") ---------------------------------------------------------------

def _spheroid_residuals(rays: np.ndarray, z: np.ndarray, c: np.ndarray, axis: np.ndarray, a: float,
                        b: float) -> np.ndarray:
    """Depth residuals z_obs - z_model along unit-z rays for a spheroid; rays that miss get a smooth penalty."""
    aa = np.outer(axis, axis)
    m = (np.eye(3) - aa) / (b * b) + aa / (a * a)
    qa = np.einsum("ni,ij,nj->n", rays, m, rays)
    qb = rays @ (m @ c)
    qc = float(c @ m @ c - 1.0)
    disc = qb * qb - qa * qc
    t0 = qb / qa
    sq = np.sqrt(np.abs(disc)) / qa
    return np.where(disc >= 0, z - (t0 - sq), np.sqrt((z - t0) ** 2 + sq * sq) + sq)


def fit_spheroid(depth: np.ndarray, mask: np.ndarray, intrinsics: CameraIntrinsics, *, max_points: int = 1500,
                 erode_px: int = 1, grid_step_deg: float = 5.0, trunc_m: float = 0.005) -> dict | None:
    """Fit a spheroid (centre, symmetry axis, semi-axes a along it and b across) to a fruit's visible depth.

    Start: the silhouette's second moments give its centre, major direction e and semi-axes (h, w) in pixels.
    Two hypotheses: prolate (axis in the plane through the camera centre and the image line along e) and oblate
    (plane along the minor direction). For each, the axis' tilt psi out of the image plane runs over a grid;
    b and a follow from the silhouette (h^2 = a^2 cos^2 psi + b^2 sin^2 psi at the centre distance D, which is
    re-centred on the depth median) and the truncated squared depth residual picks the best start. Then all
    7 parameters are refined with scipy least_squares (soft_l1) on depth residuals along the pixel rays
    (eroded mask, at most ``max_points`` pixels). Returns dict(axis, center, a, b, hypothesis, rms_m,
    n_points) or None when there are too few points or the fit is not finite.
    """
    k = 2 * int(erode_px) + 1
    inner = cv2.erode(mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)
    sel = inner & (depth > 0)
    if sel.sum() < 20:
        sel = mask & (depth > 0)
    v, u = np.nonzero(sel)
    if len(u) < 20:
        return None
    stride = max(1, len(u) // max_points)
    u, v = u[::stride], v[::stride]
    z = depth[v, u].astype(np.float64)
    rays = np.c_[(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones(len(u))]
    mom = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    cen = np.array([mom["m10"], mom["m01"]]) / mom["m00"]
    cov = np.array([[mom["mu20"], mom["mu11"]], [mom["mu11"], mom["mu02"]]]) / mom["m00"]
    ev, evec = np.linalg.eigh(cov)
    semi = 2.0 * np.sqrt(np.maximum(ev, 0.0))  # filled ellipse: variance = semi^2 / 4
    if semi[0] < 1.0:
        return None
    f = 0.5 * (intrinsics.fx + intrinsics.fy)
    kinv = np.linalg.inv(intrinsics.K)

    def ray(p):
        return kinv @ np.array([p[0], p[1], 1.0])

    los = ray(cen)
    los /= np.linalg.norm(los)
    z_med = float(np.median(z))
    starts = {}
    for hyp, e, along, across in (("prolate", evec[:, 1], semi[1], semi[0]), ("oblate", evec[:, 0], semi[0], semi[1])):
        nrm = np.cross(ray(cen), ray(cen + e))
        t_in = np.cross(nrm / np.linalg.norm(nrm), los)
        for psi in np.radians(np.arange(-90 + grid_step_deg, 90, grid_step_deg)):
            ax = math.cos(psi) * t_in + math.sin(psi) * los
            dist = z_med + 0.7 * across * z_med / f
            for _ in range(3):
                b = across * dist / f
                a2 = ((along * dist / f) ** 2 - (b * math.sin(psi)) ** 2) / max(math.cos(psi) ** 2, 1e-3)
                if a2 <= 0:
                    break
                a = math.sqrt(a2)
                r = _spheroid_residuals(rays, z, dist * los, ax, a, b)
                dist += float(np.median(r))
            else:
                r = _spheroid_residuals(rays, z, dist * los, ax, a, b)
                cost = float(np.minimum(r * r, trunc_m ** 2).sum())
                if hyp not in starts or cost < starts[hyp][0]:
                    starts[hyp] = (cost, dist * los, ax, a, b, r)
    best = None
    for hyp, (_, c0, ax0, a0, b0, r0) in starts.items():  # refine the best start of each hypothesis
        fit = _refine_spheroid(rays, z, c0, ax0, a0, b0, r0, los)
        if fit is not None and (best is None or fit[4] < best[4]):
            best = fit + (hyp,)
    if best is None:
        return None
    c, ax, a, b, cost, res, hyp = best
    return {"axis": normalise_axis(ax), "center": tuple(float(t) for t in c), "a": float(a), "b": float(b),
            "hypothesis": hyp, "rms_m": float(np.sqrt(np.mean(res * res))), "n_points": int(len(z))}


def _refine_spheroid(rays, z, c0, ax0, a0, b0, r0, los):
    """least_squares refinement of (centre, axis, a, b) from a start; (c, axis, a, b, cost, residuals) or None."""
    t1 = np.cross(ax0, los)
    t1 = t1 / np.linalg.norm(t1) if np.linalg.norm(t1) > 1e-9 else np.array([1.0, 0.0, 0.0])
    t2 = np.cross(ax0, t1)

    def unpack(x):
        ax = ax0 + x[3] * t1 + x[4] * t2
        return x[:3], ax / np.linalg.norm(ax), max(abs(x[5]), 1e-4), max(abs(x[6]), 1e-4)

    def fun(x):
        return _spheroid_residuals(rays, z, *unpack(x))

    scale = max(1e-3, 3.0 * 1.4826 * float(np.median(np.abs(r0 - np.median(r0)))))
    sol = least_squares(fun, np.r_[c0, 0.0, 0.0, a0, b0], loss="soft_l1", f_scale=scale,
                        x_scale=[0.005, 0.005, 0.005, 0.1, 0.1, 0.005, 0.005], max_nfev=200,
                        tr_solver="lsmr")  # lsmr: OpenBLAS SVD of thin 7-column matrices can be very slow
    c, ax, a, b = unpack(sol.x)
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(ax)) and math.isfinite(a) and math.isfinite(b)):
        return None
    return c, ax, a, b, float(sol.cost), fun(sol.x)
