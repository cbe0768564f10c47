"""End-effector approach direction from fruit and peduncle masks (approach-direction-ellipse-yolov8.txt, sec. 2.2).

The paper's rule: fit an ellipse E_base to the fruit region, shrink it by 15 % (E_in) and grow it by 15 % (E_out).
No peduncle pixel inside E_in -> approach from the **front**. Otherwise the peduncle lies in front of the fruit:
intersect the peduncle region with E_out and approach from the image side (left / right of the fruit centre)
where that intersection does **not** exist. Directions follow docs/conventions.md ("left" = the end-effector
comes from the image's left side).

Choices the paper leaves open (documented here and in :func:`classify_approach`):

* peduncle pixels on both sides -> approach from the side with fewer pixels; an exact tie is broken by the
  peduncle's horizontal first moment about the centre, then by ``tie_label``;
* pixels exactly on the centre column count on neither side;
* ``method="ellipse-depth"`` (ours) drops peduncle pixels that lie behind the fruit before the E_in test,
  see :func:`behind_fruit`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import CameraIntrinsics
from .pose import largest_contour

RotatedRect = tuple[tuple[float, float], tuple[float, float], float]
FITS = {"fitEllipse": cv2.fitEllipse, "ams": cv2.fitEllipseAMS, "direct": cv2.fitEllipseDirect}
METHODS = ("ellipse", "ellipse-depth")
NEIGHBOURHOODS = ("class", "touching")
OUTLINES = ("largest", "hull")


@dataclass
class ApproachEstimate:
    """Outcome of :func:`classify_approach`; ellipses are OpenCV RotatedRect tuples ((cx, cy), (w, h), angle)."""

    label: str  # "left" | "front" | "right" | "unknown" (fit failed)
    ok: bool
    reason: str
    rule: str  # which rule decided: front-clear | one-side | fewer-pixels | moment-tie | default-tie | none
    e_base: RotatedRect | None = None
    e_in: RotatedRect | None = None
    e_out: RotatedRect | None = None
    n_in: int = 0  # peduncle pixels inside E_in (after the depth filter for ellipse-depth)
    n_left: int = 0  # peduncle pixels inside E_out with u < cx
    n_right: int = 0  # peduncle pixels inside E_out with u > cx
    n_in_raw: int = 0  # peduncle pixels inside E_in before the depth filter
    n_behind: int = 0  # E_in peduncle pixels dropped as lying behind the fruit (ellipse-depth)
    in_threshold: int = 1  # n_in >= in_threshold means "peduncle in front"
    truncated: bool = False  # the fruit mask touches the image border
    method: str = "ellipse"
    fit: str = "fitEllipse"
    extra: dict = field(default_factory=dict)

    def draw(self, img: np.ndarray, colors=((255, 255, 0), (0, 255, 0), (255, 0, 255)),
             thickness: int = 1) -> np.ndarray:
        """A copy of ``img`` (H, W, 3 uint8) with E_base, E_in, E_out drawn and the label written."""
        out = np.ascontiguousarray(img.copy())
        for e, c in zip((self.e_base, self.e_in, self.e_out), colors):
            if e is not None:
                cv2.ellipse(out, e, c, thickness, cv2.LINE_AA)
        if self.e_base is not None:
            (cx, cy) = self.e_base[0]
            cv2.putText(out, self.label, (int(cx), int(cy)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1,
                        cv2.LINE_AA)
        return out


def hull_mask(mask: np.ndarray, min_frac: float = 0.05) -> np.ndarray:
    """Filled convex hull of the mask's components with >= ``min_frac`` of the largest one's area.

    Rejoins a fruit mask split by a peduncle crossing in front of it (small islands are left out).
    """
    m = np.asarray(mask).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return m.astype(bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = 1 + np.nonzero(areas >= min_frac * areas.max())[0]
    v, u = np.nonzero(np.isin(lab, keep))
    hull = cv2.convexHull(np.stack([u, v], -1).astype(np.int32).reshape(-1, 1, 2))
    out = np.zeros(m.shape, np.uint8)
    cv2.fillConvexPoly(out, hull, 1)
    return out.astype(bool) | np.isin(lab, keep)


def fit_ellipse(mask: np.ndarray, fit: str = "fitEllipse", outline: str = "largest") -> tuple[RotatedRect | None, str]:
    """E_base: ellipse fitted to the largest external contour of ``mask`` (``outline="largest"``, the paper's
    contour) or of its :func:`hull_mask` (``outline="hull"``); (None, reason) when it fails."""
    if fit not in FITS:
        raise ValueError(f"fit must be one of {tuple(FITS)}, got {fit!r}")
    if outline not in OUTLINES:
        raise ValueError(f"outline must be one of {OUTLINES}, got {outline!r}")
    if outline == "hull" and np.asarray(mask).any():
        mask = hull_mask(mask)
    contour, reason = largest_contour(mask)
    if contour is None:
        return None, reason
    try:
        (cx, cy), (w, h), ang = FITS[fit](contour)
    except cv2.error as e:  # pragma: no cover - OpenCV rejects some inputs
        return None, f"{fit} failed: {e}"
    vals = (cx, cy, w, h, ang)
    if not all(math.isfinite(x) for x in vals):
        return None, f"{fit} returned a non-finite ellipse"
    if min(w, h) < 1.0:
        return None, f"{fit} returned a degenerate ellipse (axes {w:.3g} x {h:.3g} px)"
    # a fit far larger than the contour's extent (collinear-ish points) is degenerate too
    x, y, bw, bh = cv2.boundingRect(contour)
    if max(w, h) > 4.0 * max(bw, bh) + 4.0:
        return None, f"{fit} returned an ellipse much larger than the mask ({max(w, h):.1f} px)"
    return ((float(cx), float(cy)), (float(w), float(h)), float(ang)), ""


def scale_ellipse(e: RotatedRect, factor: float) -> RotatedRect:
    """The ellipse with both axes multiplied by ``factor`` (same centre and angle)."""
    (cx, cy), (w, h), ang = e
    return ((cx, cy), (w * factor, h * factor), ang)


def ellipse_radius2(e: RotatedRect, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Normalised squared elliptical radius of pixel centres (u, v): <= 1 inside the ellipse.

    OpenCV's RotatedRect puts the ``w`` axis along (cos angle, sin angle) in image coordinates.
    """
    (cx, cy), (w, h), ang = e
    t = math.radians(ang)
    du, dv = u - cx, v - cy
    a = du * math.cos(t) + dv * math.sin(t)
    b = -du * math.sin(t) + dv * math.cos(t)
    return (a / (0.5 * w)) ** 2 + (b / (0.5 * h)) ** 2


def _window(e: RotatedRect, shape: tuple[int, int]) -> tuple[slice, slice]:
    """Pixel window (rows, cols) holding the ellipse, clipped to the image."""
    (cx, cy), (w, h), _ = e
    r = 0.5 * max(w, h) + 1
    r0, r1 = max(0, int(math.floor(cy - r))), min(shape[0], int(math.ceil(cy + r)) + 1)
    c0, c1 = max(0, int(math.floor(cx - r))), min(shape[1], int(math.ceil(cx + r)) + 1)
    return slice(r0, r1), slice(c0, c1)


def behind_fruit(fruit_mask: np.ndarray, e_base: RotatedRect, depth: np.ndarray, sel: np.ndarray,
                 intrinsics: CameraIntrinsics | None, margin_m: float,
                 support: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Which peduncle pixels ``sel`` (bool, image-shaped) lie behind the fruit (``method="ellipse-depth"``).

    The fruit's front surface is modelled as a sphere cap over E_base: with ``z_med`` the median valid fruit
    depth and ``R`` the radius in metres (``0.5 * mean(w/fx, h/fy) * z_med`` from E_base; needs intrinsics),
    the centre depth is ``z_c = z_med + 0.707 R`` (the median depth of a sphere's visible cap lies
    ``(1 - sqrt(1/2)) R`` behind its front point) and the surface depth at a pixel of normalised elliptical
    radius ``rho`` is ``z_s = z_c - R sqrt(1 - rho^2)`` (``z_c`` outside E_base). A pixel is *behind* when
    ``z > z_s + margin_m``. Without intrinsics the test is ``z > z_med + margin_m``.

    Invalid peduncle depth (0): the pixel takes the median valid depth of its connected peduncle component
    (components of ``support``, default ``sel``; thin stems often lose pixels); a component with no valid depth
    at all is kept (not behind), the safe choice for the front approach; so is everything when the fruit has
    no valid depth. Returns (behind, unresolved) boolean maps, unresolved = no depth to decide by.
    """
    behind = np.zeros(sel.shape, bool)
    unresolved = np.zeros(sel.shape, bool)
    fz = depth[fruit_mask & (depth > 0)]
    if fz.size == 0 or not sel.any():
        unresolved |= sel
        return behind, unresolved
    z_med = float(np.median(fz))
    z = depth.astype(np.float64).copy()
    sup = (sel if support is None else (support | sel)).astype(np.uint8)
    n, lab = cv2.connectedComponents(sup, connectivity=8)
    for k in np.unique(lab[sel & (depth <= 0)]):
        comp = lab == k
        vals = depth[comp & (depth > 0)]
        if vals.size:
            z[comp & (depth <= 0)] = float(np.median(vals))
        else:
            unresolved |= comp & sel
    v, u = np.nonzero(sel & ~unresolved)
    if u.size == 0:
        return behind, unresolved
    if intrinsics is None:
        thr = np.full(u.shape, z_med + margin_m)
    else:
        (_, _), (w, h), _ = e_base
        r_m = 0.5 * 0.5 * (w / intrinsics.fx + h / intrinsics.fy) * z_med
        z_c = z_med + math.sqrt(0.5) * r_m
        rho2 = np.clip(ellipse_radius2(e_base, u.astype(float), v.astype(float)), 0.0, 1.0)
        thr = z_c - r_m * np.sqrt(1.0 - rho2) + margin_m
    behind[v, u] = z[v, u] > thr
    return behind, unresolved


def classify_approach(fruit_mask: np.ndarray, peduncle_mask: np.ndarray, *, depth: np.ndarray | None = None,
                      intrinsics: CameraIntrinsics | None = None, method: str = "ellipse", shrink: float = 0.15,
                      grow: float = 0.15, fit: str = "fitEllipse", neighbourhood: str = "class",
                      min_in_px: int = 1, min_in_frac: float = 0.0, depth_margin_m: float = 0.005,
                      tie_label: str = "right", outline: str = "largest") -> ApproachEstimate:
    """Approach direction of one fruit by the ellipse rule of approach-direction-ellipse-yolov8.txt sec. 2.2.

    fruit_mask: bool (H, W) mask of the target fruit; E_base is fitted to its largest external contour with
        ``fit`` = "fitEllipse" (cv2.fitEllipse) | "ams" (fitEllipseAMS) | "direct" (fitEllipseDirect).
        A peduncle crossing the whole fruit in front splits the mask, and the largest piece alone gives a
        wrong E_base; ``outline="hull"`` fits the convex hull of the (non-tiny) pieces instead.
    peduncle_mask: bool (H, W) peduncle-class pixels (the union of all peduncle instances, as in the paper).
    neighbourhood: "class" uses every peduncle pixel inside E_out (paper); "touching" keeps only the connected
        pieces of (peduncle & E_out) that touch the fruit mask dilated by 2 px (the fruit's own peduncle).
    shrink, grow: E_in = E_base axes * (1 - shrink), E_out = axes * (1 + grow) (paper: 0.15, 0.15).
    min_in_px, min_in_frac: the peduncle is "in front" when n_in >= max(min_in_px, ceil(min_in_frac * area(E_in)))
        (paper: any pixel, i.e. 1 and 0).
    method: "ellipse" (paper) or "ellipse-depth": peduncle pixels behind the fruit (:func:`behind_fruit`, needs
        ``depth`` in metres, ``intrinsics`` recommended) are ignored in the E_in test, so a peduncle behind the
        fruit does not block the front. The side choice still uses every peduncle pixel in E_out: a lateral
        approach sweeps the whole depth of the fruit.
    Side rule: peduncle pixels in E_out are split by the E_base centre column (u < cx left, u > cx right);
    approach from the side without peduncle; if both have some, from the side with fewer pixels; tie ->
    side opposite the horizontal first moment, then ``tie_label``.
    Returns label "unknown" with ok=False when the masks are unusable or the ellipse fit fails.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if neighbourhood not in NEIGHBOURHOODS:
        raise ValueError(f"neighbourhood must be one of {NEIGHBOURHOODS}, got {neighbourhood!r}")
    if not (0.0 <= shrink < 1.0) or grow < 0.0:
        raise ValueError(f"need 0 <= shrink < 1 and grow >= 0, got shrink={shrink}, grow={grow}")
    if tie_label not in ("left", "right"):
        raise ValueError(f"tie_label must be 'left' or 'right', got {tie_label!r}")
    fruit = np.asarray(fruit_mask).astype(bool)
    ped = np.asarray(peduncle_mask).astype(bool)
    res = ApproachEstimate("unknown", False, "", "none", method=method, fit=fit)
    if fruit.ndim != 2 or ped.shape != fruit.shape:
        res.reason = f"fruit_mask {fruit.shape} and peduncle_mask {ped.shape} must be the same 2-D shape"
        return res
    if method == "ellipse-depth":
        if depth is None or np.shape(depth) != fruit.shape:
            res.reason = f"method 'ellipse-depth' needs depth of shape {fruit.shape}"
            return res
        depth = np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        depth[depth < 0] = 0.0
    e_base, why = fit_ellipse(fruit, fit, outline)
    if e_base is None:
        res.reason = why
        return res
    res.truncated = bool(fruit[0].any() or fruit[-1].any() or fruit[:, 0].any() or fruit[:, -1].any())
    res.e_base, res.e_in, res.e_out = e_base, scale_ellipse(e_base, 1 - shrink), scale_ellipse(e_base, 1 + grow)

    rows, cols = _window(res.e_out, fruit.shape)
    vv, uu = np.mgrid[rows, cols]
    r2 = ellipse_radius2(e_base, uu.astype(float), vv.astype(float))
    in_out = r2 <= (1 + grow) ** 2
    in_in = r2 <= (1 - shrink) ** 2
    p = ped[rows, cols] & in_out
    if neighbourhood == "touching" and p.any():
        near = cv2.dilate(fruit[rows, cols].astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        n, lab = cv2.connectedComponents(p.astype(np.uint8), connectivity=8)
        keep = np.unique(lab[near & p])
        p = np.isin(lab, keep[keep > 0])
    p_in = p & in_in
    res.n_in_raw = int(p_in.sum())
    if method == "ellipse-depth":
        res.extra["n_no_depth"] = 0
    if method == "ellipse-depth" and p_in.any():
        sel = np.zeros(fruit.shape, bool)
        sel[rows, cols] = p_in
        sup = np.zeros(fruit.shape, bool)
        sup[rows, cols] = p
        behind, unresolved = behind_fruit(fruit, e_base, depth, sel, intrinsics, depth_margin_m, sup)
        res.n_behind = int(behind.sum())
        res.extra["n_no_depth"] = int(unresolved.sum())
        p_in = p_in & ~behind[rows, cols]
    res.n_in = int(p_in.sum())
    (w_in, h_in) = res.e_in[1]
    res.in_threshold = max(int(min_in_px), int(math.ceil(min_in_frac * math.pi * w_in * h_in / 4)), 1)

    cx = e_base[0][0]
    left = p & (uu < cx)
    right = p & (uu > cx)
    res.n_left, res.n_right = int(left.sum()), int(right.sum())
    res.ok = True
    if res.n_in < res.in_threshold:
        res.label, res.rule = "front", "front-clear"
        res.reason = f"{res.n_in} peduncle px inside E_in (< {res.in_threshold})"
        return res
    if res.n_left != res.n_right:
        if min(res.n_left, res.n_right) == 0:
            res.rule = "one-side"
        else:
            res.rule = "fewer-pixels"
        res.label = "right" if res.n_left > res.n_right else "left"
    else:
        moment = float((uu[p] - cx).sum())
        if moment != 0.0:
            res.label, res.rule = ("right" if moment < 0 else "left"), "moment-tie"
        else:
            res.label, res.rule = tie_label, "default-tie"
    res.reason = f"peduncle in front ({res.n_in} px in E_in); E_out left {res.n_left} px, right {res.n_right} px"
    return res
