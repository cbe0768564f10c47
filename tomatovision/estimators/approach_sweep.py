"""``sweep-3d`` (ours, beyond the paper): the approach direction from the masks *and the depth map*.

The ellipse rule of approach-direction-ellipse-yolov8.txt sees only where peduncle pixels fall in the image. Here
the stem pixels (peduncle and main-stem classes, as a segmenter gives them) are back-projected with their depth
and the end-effector sweep that defines the label (tomatovision.sweep) is run on those observed points: a stem in
front of the fruit within the end-effector's radius blocks the front, one behind it does not, and a truss crossing
the fruit's face counts as well as a peduncle. What it cannot see (stems hidden behind leaves or fruit) it cannot
account for.

A stereo camera's depth is noisy (RMS growing with z^2), quantised, and has holes: on thin stems, and wherever
the scene is nearer than the camera's minimum range (0.28 m for a D435). The estimator therefore

* smooths each stem pixel's depth over its stem neighbours of similar depth, drops outliers (:func:`observe_stems`),
  and gives a stem pixel without depth the depth of a nearby stem pixel with depth in the same connected piece;
* uses occlusion order: a stem pixel inside the (convex hull of the) fruit's mask hides the fruit, so it lies
  *in front of* the fruit's surface there, whatever its measured depth says, and a stem pixel there without any
  depth gets the surface depth (:func:`classify_approach_sweep`);
* continues a peduncle that disappears behind a fruit to that fruit's surface, where its calyx is
  (:func:`continue_behind`; the caller gives the frame's fruits): a stem the camera cannot see still blocks;
* estimates the fruit centre per pixel from a sphere model, so holes in the fruit's depth (a near fruit's front
  cap below the minimum range) do not bias it (:func:`fruit_centre`);
* needs a margin that grows with the camera's depth noise at the fruit's distance before it calls a direction
  free (:func:`noise_sigma`).

The end-effector radius and the sweep length are the dataset's label protocol (``sweep.protocol_of(info)``):
the robot's end-effector is the one the labels were made for. Without depth on the fruit the estimator returns
``unknown`` (ok=False) with the reason: it cannot place the fruit, so it does not guess.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .. import sweep
from ..camera import CAMERA_MODELS, CameraIntrinsics
from ..depth_noise import DepthNoiseModel
from .approach import ApproachEstimate, hull_mask

SQRT_HALF = math.sqrt(0.5)
GENERIC_NOISE = dict(baseline_m=0.050, subpixel_px=0.08)  # a camera of unknown model: a D435-like stereo pair


def noise_sigma(z, intrinsics: CameraIntrinsics, noise_scale: float = 1.0):
    """RMS depth error (m) at depth ``z`` for the camera the intrinsics name (``intrinsics.model``).

    Intel's stereo formula ``z^2 * subpixel / (f * baseline)`` with the named RealSense model's baseline and
    sub-pixel error (tomatovision.camera.CAMERA_MODELS; "ideal" gives 0); another camera is taken as a
    D435-like pair (50 mm baseline, 0.08 px) at its own focal length.
    """
    m = CAMERA_MODELS.get(intrinsics.model, GENERIC_NOISE)
    model = DepthNoiseModel(str(intrinsics.model), intrinsics.fx, m.get("baseline_m", 0.0),
                            m.get("subpixel_px", 0.0) * noise_scale, 0.0, math.inf)  # the generator's formula
    return model.sigma_z(z)


@dataclass
class StemObservation:
    """The stem pixels of one frame, camera-independent of any crop: rays, depth and tube radius per pixel.

    ``rays`` (N, 2) are ``((u - cx) / fx, (v - cy) / fy)`` (so a crop's intrinsics project them to its pixels);
    ``z`` (N,) is the (smoothed, hole-filled) depth of the tube's near surface, 0 where nothing gave one;
    ``half_px`` (N,) the stem mask's local half-width in pixels; ``f`` the focal length (px); ``hidden`` (N,)
    marks points no pixel shows (a peduncle continued behind its fruit, :func:`continue_behind`), None: none.
    """

    rays: np.ndarray
    z: np.ndarray
    half_px: np.ndarray
    f: float
    hidden: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.z)


def _window_values(z: np.ndarray, valid: np.ndarray, v: np.ndarray, u: np.ndarray, win: int) -> np.ndarray:
    """(N, (2 win + 1)^2) depths of the valid pixels around each (v, u), NaN where invalid (row-major window)."""
    zp = np.pad(np.where(valid, z, np.nan), win, constant_values=np.nan)
    k = 2 * win + 1
    return sliding_window_view(zp, (k, k))[v, u].reshape(len(v), k * k)


def _row_nanmedian(vals: np.ndarray) -> np.ndarray:
    """``np.nanmedian(vals, axis=1)`` for rows with at least one value, bit for bit (the mean of the two middle
    values of each row's sorted non-NaN values), without numpy's masked-array path (15x faster here)."""
    s = np.sort(vals, axis=1)  # NaN sorts last
    k = np.count_nonzero(~np.isnan(vals), axis=1)
    h = k // 2
    lo = np.where(k % 2 == 1, h, h - 1)
    rows = np.arange(len(s))
    return (s[rows, lo] + s[rows, h]) / 2.0


def observe_stems(stem_mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, *,
                  edge_m: float = 0.02, smooth_px: int = 3, fill: bool = True,
                  noise_scale: float = 1.0, fill_px: float = 6.0) -> StemObservation:
    """The stem pixels of a frame with their depth, cleaned for the sweep (see the module docstring).

    Stem pixels next to something nearer by more than ``edge_m`` are dropped: a stereo camera's flying pixels
    there mix the stem's depth with the occluder's and would put phantom stem points in front of the fruit.
    Within ``smooth_px`` pixels, the median of the stem's valid depths is taken; a pixel farther from it than
    3 sigma + 5 mm (sigma from :func:`noise_sigma`; a flying pixel mixed toward a hole or another surface) is
    dropped, the others take the mean of the neighbours that agree with the median, which divides the noise
    without merging crossing stems. With ``fill``, a stem pixel without depth takes the depth of the nearest
    stem pixel with depth in its connected stem piece (8-connected), at most ``fill_px`` pixels away.
    """
    m = np.asarray(stem_mask, bool)
    if not m.any():
        return StemObservation(np.zeros((0, 2)), np.zeros(0), np.zeros(0), math.sqrt(intrinsics.fx * intrinsics.fy))
    # every step below is local (the 3 x 3 erosion, the smoothing window, the fill within fill_px) and the stem
    # pieces lie inside the stem mask's box: work on that box grown by a margin, which gives the full frame's
    # result exactly (tests/estimators/test_approach_sweep.py) at a fraction of the cost
    rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
    pad = int(smooth_px) + int(math.ceil(fill_px)) + 4
    y0, x0 = max(0, int(rows[0]) - pad), max(0, int(cols[0]) - pad)
    y1, x1 = min(m.shape[0], int(rows[-1]) + 1 + pad), min(m.shape[1], int(cols[-1]) + 1 + pad)
    x0 -= x0 % 16  # the same SIMD lanes as the full frame's rows: OpenCV's distance transforms round alike
    m = m[y0:y1, x0:x1]
    d = np.nan_to_num(np.asarray(depth, np.float32)[y0:y1, x0:x1], nan=0.0, posinf=0.0, neginf=0.0)
    d[d < 0] = 0
    nearest = cv2.erode(np.where(d > 0, d, np.float32(np.inf)), cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3)))
    valid = m & (d > 0) & (nearest >= d - np.float32(edge_m))
    z = d.astype(np.float64) * valid
    if smooth_px > 0 and valid.any():
        # robust local depth: the median of the stem's valid neighbours; a pixel far from it (a flying pixel
        # mixed toward a hole or another surface) is dropped, the rest take the mean of the agreeing neighbours
        vv, uu = np.nonzero(valid)
        vals = _window_values(z, valid, vv, uu, int(smooth_px))
        med = _row_nanmedian(vals)  # every row holds its own pixel
        tol = (3.0 * noise_sigma(med, intrinsics, noise_scale) + 0.005)[:, None]
        agree = np.abs(vals - med[:, None]) <= tol
        keep = np.abs(z[vv, uu] - med) <= tol[:, 0]
        zs = np.where(agree, vals, 0.0).sum(1) / np.maximum(agree.sum(1), 1)
        valid[vv[~keep], uu[~keep]] = False
        z[vv, uu] = np.where(keep, zs, 0.0)
    if fill and valid.any() and (m & ~valid).any():
        # nearest valid stem pixel (L2) of every pixel; kept only where it is in the same stem piece
        _, lab = cv2.connectedComponents(m.astype(np.uint8), connectivity=8)
        src = np.where(valid, 0, 1).astype(np.uint8)
        dist, near = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
        vv, uu = np.nonzero(valid)
        idx = np.zeros(int(near.max()) + 1, np.int64)  # label -> flat index of its zero pixel
        idx[near[vv, uu]] = vv * m.shape[1] + uu
        hv, hu = np.nonzero(m & ~valid)
        k = idx[near[hv, hu]]
        same = (lab.ravel()[k] == lab[hv, hu]) & (dist[hv, hu] <= fill_px)
        z[hv[same], hu[same]] = z.ravel()[k[same]]
    half = cv2.dilate(cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, 3), np.ones((5, 5), np.uint8))
    v, u = np.nonzero(m)
    rays = np.stack([(u + x0 - intrinsics.cx) / intrinsics.fx, (v + y0 - intrinsics.cy) / intrinsics.fy], -1)
    return StemObservation(rays, z[v, u], np.maximum(half[v, u] - 0.5, 0.5).astype(np.float64),
                           math.sqrt(intrinsics.fx * intrinsics.fy))


def _median(x: np.ndarray) -> float:
    """``np.median`` of a small 1-D array without NaN (the same value, a fraction of its overhead)."""
    x = np.sort(x)
    n = len(x)
    return float((x[(n - 1) // 2] + x[n // 2]) / 2.0)


def continue_behind(obs: StemObservation, peduncle: np.ndarray, fruits, depth: np.ndarray,
                    intrinsics: CameraIntrinsics, *, ring_px: int = 4, max_m: float = 0.05,
                    noise_scale: float = 1.0) -> StemObservation:
    """``obs`` plus the hidden part of each peduncle that goes behind a fruit: points on the segment from where
    it disappears to the nearest point of that fruit's surface (a peduncle ends on its fruit's calyx).

    peduncle: bool (H, W) peduncle pixels (those of ``obs`` count). fruits: (mask, centre (3,), radius, (x0, y0))
    of every fruit of the frame (centre and radius e.g. from :func:`fruit_centre`; the mask a window of the frame
    whose top-left pixel is (x0, y0), or the whole frame with the offset left out). A peduncle piece (8-connected)
    touching a fruit (within ``ring_px`` outside its mask) is continued when its median depth there is behind the
    fruit's sphere surface on that ray by more than 3 sigma_z (the stub is hidden by the fruit, not in front of
    it) and the segment is at most ``max_m`` long. The points are ``hidden``: the occlusion order leaves them
    behind the fruit.
    """
    K = intrinsics
    ped = np.asarray(peduncle, bool)
    h, w = ped.shape
    if not len(obs) or not ped.any() or not fruits:
        return obs
    uv = np.stack([obs.rays[:, 0] * K.fx + K.cx, obs.rays[:, 1] * K.fy + K.cy], -1)
    u, v = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    inb = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    idx = np.flatnonzero(inb & (obs.z > 0))
    idx = idx[ped[v[idx], u[idx]]]
    if not len(idx):
        return obs
    rows, cols = np.flatnonzero(ped.any(1)), np.flatnonzero(ped.any(0))  # the pieces' labels on the mask's box
    py0, px0, py1, px1 = int(rows[0]), int(cols[0]), int(rows[-1]) + 1, int(cols[-1]) + 1
    _, lab = cv2.connectedComponents(ped[py0:py1, px0:px1].astype(np.uint8), connectivity=8)
    comp = lab[v[idx] - py0, u[idx] - px0]
    kernel = np.ones((2 * ring_px + 1, 2 * ring_px + 1), np.uint8)
    extra = []
    for fruit in fruits:
        fm, c, r = fruit[:3]
        ox, oy = fruit[3] if len(fruit) > 3 else (0, 0)
        fm = np.asarray(fm, bool)
        rows, cols = np.flatnonzero(fm.any(1)), np.flatnonzero(fm.any(0))
        if not len(rows):
            continue
        y0, x0 = max(0, oy + rows[0] - ring_px), max(0, ox + cols[0] - ring_px)  # frame pixels
        y1, x1 = min(h, oy + rows[-1] + 1 + ring_px), min(w, ox + cols[-1] + 1 + ring_px)
        win = np.zeros((y1 - y0, x1 - x0), bool)
        sy, sx = slice(max(y0 - oy, 0), min(y1 - oy, fm.shape[0])), slice(max(x0 - ox, 0), min(x1 - ox, fm.shape[1]))
        win[sy.start + oy - y0:sy.stop + oy - y0, sx.start + ox - x0:sx.stop + ox - x0] = fm[sy, sx]
        ring = cv2.dilate(win.astype(np.uint8), kernel).astype(bool) & ~win
        near = (v[idx] >= y0) & (v[idx] < y1) & (u[idx] >= x0) & (u[idx] < x1)
        touch = np.zeros(len(idx), bool)
        touch[near] = ring[v[idx[near]] - y0, u[idx[near]] - x0]
        c = np.asarray(c, float)
        for piece in np.unique(comp[touch]):
            sel = idx[touch & (comp == piece)]
            zt = _median(obs.z[sel])
            rt = _median(obs.half_px[sel]) * zt / obs.f
            ray = np.append(obs.rays[sel].mean(0), 1.0)
            b, a = float(ray @ c), float(ray @ ray)
            disc = b * b - a * (float(c @ c) - r * r)
            z_surf = (b - math.sqrt(disc)) / a if disc > 0 else float(c[2])  # the sphere's near side on the ray
            if zt <= z_surf + 3.0 * float(noise_sigma(zt, K, noise_scale)):
                continue  # in front of the fruit, or at its rim: not hidden by it
            e = ray * zt + ray / math.sqrt(a) * rt  # the stub's centre line where it disappears
            p = c + r * (e - c) / np.linalg.norm(e - c)  # the nearest point of the fruit's surface
            length = float(np.linalg.norm(p - e))
            if not 1e-3 < length <= max_m:
                continue
            n = max(int(math.ceil(length / max(rt, 1e-3))), 2)
            extra.append((e + np.linspace(0.0, 1.0, n + 1)[1:, None] * (p - e), rt))
    if not extra:
        return obs
    q = np.concatenate([x[0] for x in extra])
    rad = np.concatenate([np.full(len(x[0]), x[1]) for x in extra])
    zs = q[:, 2] - rad  # the tube's near surface: _points pushes it back by the radius
    hid = np.concatenate([np.zeros(len(obs), bool) if obs.hidden is None else obs.hidden, np.ones(len(q), bool)])
    return StemObservation(np.concatenate([obs.rays, q[:, :2] / q[:, 2:3]]), np.concatenate([obs.z, zs]),
                           np.concatenate([obs.half_px, rad * obs.f / zs]), obs.f, hid)


def stem_points(stem_mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics,
                edge_m: float = 0.02, **kw) -> tuple[np.ndarray, np.ndarray]:
    """Estimated centre-line points (N, 3) of the stems seen in ``stem_mask`` and their tube radii (N,).

    :func:`observe_stems`, then each pixel with depth is back-projected and pushed back along its ray by the
    local tube radius (the mask's half-width in metres at the pixel's depth), so the points and radii describe
    the tube as the label's centre lines do. Pixels left without depth are omitted.
    """
    obs = observe_stems(stem_mask, depth, intrinsics, edge_m=edge_m, **kw)
    return _points(obs.rays, obs.z, obs.half_px, obs.f)


def _obs_points(obs: StemObservation, z: np.ndarray, changed: np.ndarray | None):
    """:func:`_points` of ``obs`` with depths ``z`` that differ from ``obs.z`` only where ``changed``: the
    unchanged points are back-projected once per observation (the same points, in another order)."""
    base = getattr(obs, "_base_points", None)
    if base is None:
        base = _points(obs.rays, obs.z, obs.half_px, obs.f)
        obs._base_points = base
    if changed is None:
        return base
    ok = obs.z > 0
    rows = np.flatnonzero(~changed[ok])
    new = _points(obs.rays[changed], z[changed], obs.half_px[changed], obs.f)
    return np.concatenate([base[0][rows], new[0]]), np.concatenate([base[1][rows], new[1]])


def _points(rays: np.ndarray, z: np.ndarray, half_px: np.ndarray, f: float) -> tuple[np.ndarray, np.ndarray]:
    ok = z > 0
    z = z[ok]
    r = half_px[ok] * z / f
    p = np.concatenate([rays[ok] * z[:, None], z[:, None]], axis=1)
    p += p / np.linalg.norm(p, axis=1, keepdims=True) * r[:, None]
    return p, r


def silhouette_edge(fruit_mask: np.ndarray, depth: np.ndarray, tol_m: float = 0.01, reach: int = 2
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The outer contour pixels (N, 2) (u, v) of the fruit mask and which of them are its true silhouette.

    A contour pixel is an *occlusion* edge when something within ``reach`` pixels outside the mask is nearer
    than the fruit by more than ``tol_m`` (a leaf, a stem or another fruit in front cut the fruit's outline
    there) or the image border is that near; otherwise the outline there is the fruit's own.
    """
    m = np.asarray(fruit_mask, bool)
    cs, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return np.zeros((0, 2), int), np.zeros(0, bool)
    pts = np.concatenate([c[:, 0, :] for c in cs])
    d = np.asarray(depth)
    fz = d[m & (d > 0)]
    zref = float(np.median(fz)) if fz.size else 0.0
    h, w = m.shape
    offs = np.arange(-reach, reach + 1)
    dy, dx = (o.reshape(-1, 1) for o in np.meshgrid(offs, offs, indexing="ij"))  # every offset at once
    uu, vv = pts[None, :, 0] + dx, pts[None, :, 1] + dy
    good = ((uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)).all(0)
    uu, vv = np.clip(uu, 0, w - 1), np.clip(vv, 0, h - 1)
    dz = d[vv, uu]
    good &= ~(~m[vv, uu] & (dz > 0) & (dz < zref - tol_m)).any(0)
    return pts, good


def _circle(u: np.ndarray, v: np.ndarray) -> tuple[float, float, float]:
    """Least-squares (Kasa) circle through the points: centre (u, v) and radius in pixels."""
    a = np.stack([u, v, np.ones_like(u)], 1)
    s, *_ = np.linalg.lstsq(a, u * u + v * v, rcond=None)
    cu, cv_ = s[0] / 2, s[1] / 2
    return float(cu), float(cv_), math.sqrt(max(float(s[2] + cu * cu + cv_ * cv_), 0.0))


def fruit_centre(fruit_mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, *, hull: bool = True,
                 outline: bool = True) -> tuple[np.ndarray, float, dict[str, float]] | None:
    """Centre, radius and extents of the fruit from its mask and depth (None: fewer than 4 pixels with depth).

    The fruit's silhouette is the convex hull of its mask's pieces (``hull``; a peduncle or calyx in front cuts
    holes and notches in the visible mask, and the silhouette of a convex fruit contains the hull of what is
    seen). Its area gives the pixel radius ``rho_px`` and its centroid the centre's ray. The fruit is modelled as
    a sphere: a pixel at normalised radius ``s`` from the centroid sees the surface at ``z_c - r sqrt(1 - s^2)``,
    so each valid inner pixel (``s <= 0.85``) gives an estimate of the centre depth ``z_c`` and their median is
    taken (missing pixels, e.g. a front cap nearer than the camera's minimum range, do not bias it);
    ``r = rho_px z_c / f``. Extents (how far the surface reaches toward each sweep) are ``r``.
    """
    return _fruit_centre(np.asarray(fruit_mask, bool), depth, intrinsics, hull, outline)[0]


def _fruit_centre(m: np.ndarray, depth, intrinsics, hull: bool, outline: bool):
    """:func:`fruit_centre` and the silhouette it used (the sweep's occlusion test reuses it)."""
    if not m.any():
        return None, None
    sil = hull_mask(m) if hull else m
    d = np.asarray(depth)
    inner = cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    sel = (inner if inner.sum() >= 8 else m) & (d > 0)
    if sel.sum() < 4:
        return None, sil
    vs, us = np.nonzero(sil)
    cu, cv_ = float(us.mean()), float(vs.mean())
    rad_px = math.sqrt(sil.sum() / math.pi)
    if outline:  # an occluded fruit: a circle through its own outline, not the centroid of what is left
        pts, good = silhouette_edge(m, d)
        if 0 < good.sum() < len(good) and good.sum() >= max(12, 0.3 * len(good)):
            ou, ov, orad = _circle(pts[good, 0].astype(float), pts[good, 1].astype(float))
            if math.hypot(ou - cu, ov - cv_) < 0.5 * rad_px and rad_px <= orad < 1.5 * rad_px:
                cu, cv_, rad_px = ou, ov, orad
    f = math.sqrt(intrinsics.fx * intrinsics.fy)
    v, u = np.nonzero(sel)
    z = d[v, u].astype(np.float64)
    s2 = ((u - cu) ** 2 + (v - cv_) ** 2) / (rad_px * rad_px)
    use = s2 <= 0.85 ** 2
    if use.sum() < 4:
        use = np.ones(len(z), bool)
    zc = float(np.median(z)) + SQRT_HALF * rad_px * float(np.median(z)) / f  # first guess: cap median
    for _ in range(2):
        r = rad_px * zc / f
        zc = float(np.median(z[use] + r * np.sqrt(np.clip(1.0 - s2[use], 0.0, 1.0))))
    r = rad_px * zc / f
    c = intrinsics.backproject(np.array([cu, cv_]), zc)
    return (c, r, {"front": r, "left": r, "right": r}), sil


def place_fruit(fruit_mask: np.ndarray, depth, intrinsics: CameraIntrinsics):
    """(:func:`fruit_centre`'s result, the silhouette it used): what :func:`classify_approach_sweep` places the
    fruit by, computed once where a caller needs the centre too (``placed=``)."""
    return _fruit_centre(np.asarray(fruit_mask, bool), depth, intrinsics, True, True)


def _gaps(pts: np.ndarray, c, dirs: dict, extent: dict, radii, length: float, k: int) -> tuple[dict, dict]:
    """:func:`sweep.gap` of every direction up to the fruit's extent, and of the sides up to its centre plane
    (``deep``), with the same arithmetic, sharing the points' offsets and lateral distances."""
    if len(pts) < k:
        return {n: math.inf for n in dirs}, {n: math.inf for n in ("left", "right")}
    rel = np.asarray(pts, float) - np.asarray(c, float)
    rad = np.broadcast_to(radii, (len(rel),))
    gaps, deep = {}, {}
    for n, d in dirs.items():
        ax = rel @ d
        stops = [(gaps, -extent[n])] + ([(deep, 0.0)] if n in ("left", "right") else [])
        inside = (ax <= max(s for _, s in stops)) & (ax >= -length)
        lat = np.linalg.norm(rel[inside] - np.outer(ax[inside], d), axis=1) - rad[inside]
        axi = ax[inside]
        for out, stop in stops:
            sel = axi <= stop
            out[n] = float(np.partition(lat[sel], k - 1)[k - 1]) if sel.sum() >= k else math.inf
    return gaps, deep


def classify_approach_sweep(fruit_mask: np.ndarray, stem_mask: np.ndarray | None, depth: np.ndarray,
                            intrinsics: CameraIntrinsics, *, points=None,
                            radius: float = sweep.EE_RADIUS_M, length: float = sweep.SWEEP_LENGTH_M,
                            allow_blocked: bool = False, k: int = 2, margin: float = 0.0,
                            noise_k: float = 1.0, occlusion: bool = True, noise_scale: float = 1.0,
                            occ_rho: float = 0.8, placed=None) -> ApproachEstimate:
    """Approach direction by the end-effector sweep on observed stem points (see the module docstring).

    stem_mask: bool (H, W) peduncle | main_stem pixels; or pass ``points`` once per frame: a
    :class:`StemObservation` (:func:`observe_stems`; full use of occlusion order) or the (points, radii) of
    :func:`stem_points`. radius, length: the end-effector radius and how far before the fruit the sweep starts
    (the dataset's label protocol, ``sweep.protocol_of(info)``).
    allow_blocked: return "blocked" when no direction is free (default: the direction with the widest gap, as a
    robot that must pick one of the three would). k: a gap is the k-th smallest lateral distance, so a few stray
    points do not block a direction. margin + noise_k * sigma_z(fruit depth): a direction counts as free only
    with that much to spare (stems partly hidden, depth noise and the estimated centre make the observed gap
    uncertain). occlusion: stem pixels inside the fruit's silhouette are put in front of its surface.
    placed: :func:`place_fruit` of this very mask, depth and intrinsics, when the caller has it already.
    """
    res = ApproachEstimate("unknown", False, "", "none", method="sweep-3d", fit="-")
    fruit_mask = np.asarray(fruit_mask, bool)
    est, sil = place_fruit(fruit_mask, depth, intrinsics) if placed is None else placed
    if est is None:
        has = fruit_mask & (np.asarray(depth) > 0)
        inner = cv2.erode(fruit_mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        res.reason = (f"no depth on the fruit ({int((has & inner).sum())} interior mask pixels with depth, "
                      f"{int(has.sum())} in all; need 4): cannot place it")
        return res
    c, r, extent = est
    if points is None:
        points = (observe_stems(stem_mask, depth, intrinsics, noise_scale=noise_scale) if stem_mask is not None
                  else (np.zeros((0, 3)), np.zeros(0)))
    n_front = 0
    if isinstance(points, StemObservation):
        obs = points
        z = obs.z.copy()
        if occlusion and len(obs):
            pts_uv = np.stack([obs.rays[:, 0] * intrinsics.fx + intrinsics.cx,
                               obs.rays[:, 1] * intrinsics.fy + intrinsics.cy], -1)
            ui, vi = np.rint(pts_uv[:, 0]).astype(int), np.rint(pts_uv[:, 1]).astype(int)
            h, w = fruit_mask.shape
            inb = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
            over = np.zeros(len(z), bool)
            over[inb] = sil[vi[inb], ui[inb]] & ~fruit_mask[vi[inb], ui[inb]]
            # only well inside the silhouette: near the rim the surface depth (and which side) is uncertain
            cu = intrinsics.fx * c[0] / c[2] + intrinsics.cx
            cv_ = intrinsics.fy * c[1] / c[2] + intrinsics.cy
            rad_px = r * math.sqrt(intrinsics.fx * intrinsics.fy) / c[2]
            over &= np.hypot(pts_uv[:, 0] - cu, pts_uv[:, 1] - cv_) <= occ_rho * rad_px
            if obs.hidden is not None:  # a stem continued behind this fruit stays behind it
                over &= ~obs.hidden
            if over.any():
                # the fruit's sphere surface along each ray: the stem's near surface is in front of it
                ray = np.concatenate([obs.rays[over], np.ones((int(over.sum()), 1))], 1)
                b = ray @ c
                a = (ray * ray).sum(1)
                disc = np.maximum(b * b - a * (c @ c - r * r), 0.0)
                z_surf = (b - np.sqrt(disc)) / a
                r_t = obs.half_px[over] * z_surf / obs.f
                lim = z_surf - 2.0 * r_t
                zo = z[over]
                z[over] = np.where((zo <= 0) | (zo > lim), lim, zo)
                n_front = int(over.sum())
        pts, radii = _obs_points(obs, z, over if n_front else None)
    else:
        pts, radii = points
    gaps, deep = _gaps(pts, c, sweep.approach_directions(c), extent, radii, length, k)
    spare = margin + noise_k * float(noise_sigma(c[2], intrinsics, noise_scale))
    res.label = sweep.decide(gaps, deep, radius + spare, allow_blocked)
    res.ok, res.rule = True, "sweep"
    res.reason = f"sweep with radius {radius:.3f} m + {spare * 1000:.1f} mm to spare"
    res.truncated = bool(fruit_mask[0].any() or fruit_mask[-1].any() or fruit_mask[:, 0].any()
                         or fruit_mask[:, -1].any())
    res.extra = {"center": [float(x) for x in c], "radius_m": r, "n_points": int(len(pts)),
                 "n_occluding": n_front,
                 "gaps_m": {k: (round(v, 4) if math.isfinite(v) else None) for k, v in gaps.items()}}
    return res
