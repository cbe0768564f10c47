"""Where a fruit's peduncle meets it: a point on the fruit's growth axis, seen in the image (ours).

A tomato hangs from its peduncle, which leaves the fruit at the calyx, the stem end of the growth axis
(docs/conventions.md: the axis runs calyx to blossom end). In the image the axis' projection therefore passes
through the centroid of the silhouette and, near its edge, through the point where the peduncle meets the
fruit. That point tells which of the silhouette's two axes is the growth axis (the long one for a prolate
fruit, the short one for an oblate fruit), which the silhouette alone cannot, and it gives the axis' image
direction where the silhouette is nearly round.

The visible peduncle seldom touches the fruit's mask: the calyx (its own class) sits between them, so the
attachment is taken as the peduncle pixels nearest the fruit mask, up to ``max_gap_px`` away. With a model's
masks the peduncles carry no fruit id; :func:`attachment_point` associates them by proximity (the connected
component of the peduncle mask nearest the fruit), which is also what it does with a fruit's own
ground-truth peduncle instance.
"""
from __future__ import annotations

import cv2
import numpy as np

MAX_GAP_PX = 10.0  # peduncle pixels farther from the fruit mask than this are not its attachment (train split)
BAND_PX = 2.0  # the attachment: peduncle pixels within this of the nearest one's distance to the mask


def attachment_point(fruit_mask: np.ndarray, peduncle_mask: np.ndarray | None, *, max_gap_px: float = MAX_GAP_PX,
                     band_px: float = BAND_PX) -> dict | None:
    """The image point (u, v) where the peduncle meets the fruit, or None when no peduncle is near enough.

    fruit_mask, peduncle_mask: bool (H, W) of the same shape (peduncle_mask: the fruit's own peduncle
    instance, or the union of all peduncle instances near it). Returns dict(uv, gap_px: distance of the nearest
    peduncle pixel to the fruit mask, n_pixels: pixels averaged into uv, component_px: size of the associated
    peduncle component).
    """
    if peduncle_mask is None:
        return None
    fruit = np.asarray(fruit_mask, bool)
    ped = np.asarray(peduncle_mask, bool)
    if ped.shape != fruit.shape or not ped.any() or not fruit.any():
        return None
    # distance of every pixel to the nearest fruit pixel (0 on the fruit); only a window around the peduncle
    # pixels that can be within max_gap_px is needed, but the crop is small already
    dist = cv2.distanceTransform((~fruit).astype(np.uint8), cv2.DIST_L2, 5)
    near = ped & (dist <= max_gap_px)
    if not near.any():
        return None
    n_lab, lab = cv2.connectedComponents(ped.astype(np.uint8), connectivity=8)
    v, u = np.nonzero(near)
    d = dist[v, u]
    comp = lab[v, u]
    best = comp[int(np.argmin(d))]  # the peduncle component nearest the fruit
    sel = comp == best
    v, u, d = v[sel], u[sel], d[sel]
    dmin = float(d.min())
    band = d <= dmin + band_px
    return {"uv": (float(u[band].mean()), float(v[band].mean())), "gap_px": dmin, "n_pixels": int(band.sum()),
            "component_px": int((lab == best).sum())}
