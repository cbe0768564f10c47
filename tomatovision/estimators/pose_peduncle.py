"""Where a fruit's peduncle meets it: a point on the fruit's growth axis, in the image and in 3-D (ours).

A tomato hangs from its peduncle, which leaves the fruit at the calyx, the stem end of the growth axis
(docs/conventions.md: the axis runs calyx to blossom end). In the image the axis' projection therefore passes
through the centroid of the silhouette and, near its edge, through the point where the peduncle meets the
fruit. That point tells which of the silhouette's two axes is the growth axis (the long one for a prolate
fruit, the short one for an oblate fruit), which the silhouette alone cannot, and it gives the axis' image
direction where the silhouette is nearly round. With depth, the same pixels back-projected give the
attachment in 3-D (``xyz``): the line from the fruit's 3-D centre to it is the growth axis, tilt included
(:mod:`.pose_conjugate` uses it as a prior of the tilt).

The visible peduncle seldom touches the fruit's mask: the calyx (its own class) sits between them, so the
attachment is taken as the peduncle pixels nearest the fruit mask, up to ``max_gap_px`` away. With a model's
masks the peduncles carry no fruit id; :func:`attachment_point` associates them: the peduncle mask is cut
into pieces (its connected components), and a piece is accepted only when its end nearest the fruit lies
within ``max_gap_px`` of this fruit's mask and is nearer to this fruit than to any other fruit's mask
(``other_fruits``); of the accepted pieces the nearest is the attachment. With a fruit's own ground-truth
peduncle instance the same rule runs without ``other_fruits``.
"""
from __future__ import annotations

import cv2
import numpy as np

MAX_GAP_PX = 10.0  # peduncle pixels farther from the fruit mask than this are not its attachment (train split)
BAND_PX = 2.0  # the attachment: peduncle pixels within this of the nearest one's distance to the mask
END_PX = 6.0  # a piece must end at the fruit: its pixels within this of its end nearest the fruit lie to one side
END_SHARE = 0.1  # ... all but this share of them (a peduncle passing by has its pixels on both sides)
TUBE_RADIUS_M = 0.0015  # the band pixels are pushed back this far along their rays (train split; module doc)


def attachment_point(fruit_mask: np.ndarray, peduncle_mask: np.ndarray | None, *, max_gap_px: float = MAX_GAP_PX,
                     band_px: float = BAND_PX, other_fruits: np.ndarray | None = None,
                     depth: np.ndarray | None = None, intrinsics=None,
                     tube_radius_m: float = TUBE_RADIUS_M, end_px: float = END_PX,
                     end_share: float = END_SHARE) -> dict | None:
    """The image point (u, v) where the peduncle meets the fruit, or None when no peduncle is near enough.

    fruit_mask, peduncle_mask: bool (H, W) of the same shape (peduncle_mask: the fruit's own peduncle
    instance, or the union of all peduncle instances near it). other_fruits: bool (H, W), the other fruits'
    masks (module doc: a piece nearer to one of them is not this fruit's). depth (metres, 0 = invalid) and
    intrinsics: also give the attachment in 3-D (``xyz``, camera frame: the median of the band's back-projected
    pixels pushed ``tube_radius_m`` along their rays; None when the band has no depth).

    Returns dict(uv, gap_px: distance of the nearest peduncle pixel to the fruit mask, n_pixels: pixels averaged
    into uv, component_px: size of the associated peduncle piece, xyz, n_depth: band pixels with depth,
    n_pieces / n_rejected: pieces within reach and those refused as nearer another fruit).
    """
    if peduncle_mask is None:
        return None
    fruit = np.asarray(fruit_mask, bool)
    ped = np.asarray(peduncle_mask, bool)
    if ped.shape != fruit.shape or not ped.any() or not fruit.any():
        return None
    dist = cv2.distanceTransform((~fruit).astype(np.uint8), cv2.DIST_L2, 5)  # 0 on the fruit
    near = ped & (dist <= max_gap_px)
    if not near.any():
        return None
    n_lab, lab = cv2.connectedComponents(ped.astype(np.uint8), connectivity=8)
    v, u = np.nonzero(near)
    d = dist[v, u]
    comp = lab[v, u]
    d_other = None
    if other_fruits is not None:
        oth = np.asarray(other_fruits, bool) & ~fruit
        if oth.shape == fruit.shape and oth.any():
            d_other = cv2.distanceTransform((~oth).astype(np.uint8), cv2.DIST_L2, 5)[v, u]
    pieces = np.unique(comp)
    fv, fu = np.nonzero(fruit)
    cen = np.array([fu.mean(), fv.mean()])
    best, best_d, n_rej = None, np.inf, 0
    for c in pieces:  # each piece's end nearest the fruit must be nearer this fruit than any other
        sel = np.nonzero(comp == c)[0]
        dmin = float(d[sel].min())
        nearest = sel[d[sel] <= dmin + 0.5]
        i = nearest[int(np.argmin(np.hypot(u[nearest] - cen[0], v[nearest] - cen[1])))]
        if d_other is not None and not d[i] < d_other[i]:
            n_rej += 1
            continue
        if end_px > 0 and not _is_end(lab == c, u[i], v[i], end_px, end_share):
            n_rej += 1
            continue
        if d[i] < best_d:
            best, best_d = c, float(d[i])
    if best is None:
        return None
    sel = comp == best
    v, u, d = v[sel], u[sel], d[sel]
    band = d <= best_d + band_px
    out = {"uv": (float(u[band].mean()), float(v[band].mean())), "gap_px": best_d, "n_pixels": int(band.sum()),
           "component_px": int((lab == best).sum()), "xyz": None, "n_depth": 0, "n_pieces": int(len(pieces)),
           "n_rejected": n_rej}
    if depth is not None and intrinsics is not None:
        ub, vb = u[band], v[band]
        z = np.asarray(depth, np.float64)[vb, ub]
        okz = np.isfinite(z) & (z > 0)
        if okz.any():
            p = intrinsics.backproject(np.stack([ub[okz], vb[okz]], -1), z[okz])
            p = p + tube_radius_m * p / np.linalg.norm(p, axis=1, keepdims=True)
            out["xyz"] = [float(t) for t in np.median(p, axis=0)]
            out["n_depth"] = int(okz.sum())
    return out


def _is_end(piece: np.ndarray, u0: float, v0: float, radius: float, share: float) -> bool:
    """Whether (u0, v0) is an end of ``piece``: of its pixels within ``radius``, at most ``share`` lie on the far
    side of the point along their main direction (a piece passing by has about half on each side)."""
    h, w = piece.shape
    r = int(np.ceil(radius))
    y0, y1, x0, x1 = max(0, int(v0) - r), min(h, int(v0) + r + 1), max(0, int(u0) - r), min(w, int(u0) + r + 1)
    vv, uu = np.nonzero(piece[y0:y1, x0:x1])
    du, dv = uu + x0 - u0, vv + y0 - v0
    keep = np.hypot(du, dv) <= radius
    du, dv = du[keep], dv[keep]
    if len(du) < 4:
        return True  # a stub: nothing to tell
    p = np.stack([du, dv], -1).astype(float)
    lam, vec = np.linalg.eigh(p.T @ p)
    t = p @ vec[:, 1]
    t = t[np.abs(t) > 0.5]
    if len(t) == 0:
        return True
    return min((t > 0).sum(), (t < 0).sum()) <= share * len(t)


def calyx_point(fruit_mask: np.ndarray, calyx_mask: np.ndarray | None, *, max_gap_px: float = MAX_GAP_PX,
                min_px: int = 5) -> dict | None:
    """The calyx's centre (u, v): the stem end of the growth axis, so it lies on the axis' projection like the
    peduncle's attachment (module doc); None without a calyx on or within ``max_gap_px`` of the fruit mask.

    calyx_mask: bool (H, W), the fruit's own calyx instance (a model's masks carry no calyx class). Its pixels
    within reach are averaged (at least ``min_px`` of them). Returns dict(uv, n_pixels, gap_px, source="calyx")."""
    if calyx_mask is None:
        return None
    fruit = np.asarray(fruit_mask, bool)
    cal = np.asarray(calyx_mask, bool)
    if cal.shape != fruit.shape or not cal.any() or not fruit.any():
        return None
    dist = cv2.distanceTransform((~fruit).astype(np.uint8), cv2.DIST_L2, 5)
    near = cal & (dist <= max_gap_px)
    if int(near.sum()) < min_px:
        return None
    v, u = np.nonzero(near)
    return {"uv": (float(u.mean()), float(v.mean())), "n_pixels": int(near.sum()), "gap_px": float(dist[v, u].min()),
            "xyz": None, "source": "calyx"}
