"""``unet-seg``: fruit, peduncle and main-stem instances from one full-resolution U-Net on RGB-D.

The stem-seg network (:mod:`.stem_seg`) with two fruit outputs instead of one: **fruit edge** (fruit pixels
within ``r`` of their instance's boundary) and **fruit core** (the rest; ``r`` grows with the fruit,
:func:`core_radius`). Touching and overlapping fruits are separated where their cores are: each 4-connected
core component is one fruit, grown back over the fruit pixels nearest to it (:func:`fruit_instances`), the
boundary-class recipe of cell segmentation. Peduncles and main stems are stem-seg's components. The frame is
never resized, so small fruits and thin peduncles keep their pixels; trained with the depth channel dropped on
some crops, it also runs on RGB-only photos (depth 0 = no reading).
"""
from __future__ import annotations

import numpy as np

from ..instances import Instance, Instances, encode_mask
from .stem_seg import CLASSES as PARTS, StemSeg, instances_from_probs

EDGE, CORE = 1 + len(PARTS), 2 + len(PARTS)  # network outputs 3 and 4
MIN_CORE_PX = 4
GROW_PX = 3.0  # how far beyond its core's own radius a fruit may grow back (edge band plus slack)


def core_radius(area_px: float) -> float:
    """Edge-band width (px) of a fruit of ``area_px`` visible pixels: 0.2 of its equivalent radius, in [1.5, 6]."""
    return float(np.clip(0.2 * np.sqrt(area_px / np.pi), 1.5, 6.0))


def core_mask(mask: np.ndarray) -> np.ndarray:
    """The training target's core of one visible fruit mask: its pixels farther than :func:`core_radius` from the
    mask's boundary (a mask too thin to have one keeps its innermost pixels)."""
    import cv2

    m = np.ascontiguousarray(mask, np.uint8)
    d = cv2.distanceTransform(np.pad(m, 1), cv2.DIST_L2, 3)[1:-1, 1:-1]
    r = core_radius(float(m.sum()))
    core = d > r
    if not core.any() and m.any():
        core = d >= d.max()
    return core


def fruit_instances(prob: np.ndarray, label: np.ndarray, min_area: int = 8) -> Instances:
    """Fruit instances from the class probabilities (module doc): one per 4-connected core component of at least
    ``MIN_CORE_PX`` pixels, holding the fruit pixels (edge or core) nearest to that component and within its
    radius plus ``GROW_PX``; scored by the mean core probability over the core times the mean fruit probability
    (edge + core) over the instance."""
    import cv2
    from scipy import ndimage

    h, w = label.shape
    out = Instances(image_size=(h, w))
    core = (label == CORE).astype(np.uint8)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=4)
    keep = [j for j in range(1, n) if stats[j, cv2.CC_STAT_AREA] >= MIN_CORE_PX]
    if not keep:
        return out
    fruit = label >= EDGE
    dist, (iy, ix) = ndimage.distance_transform_edt(core == 0, return_indices=True)
    owner = comp[iy, ix]
    p_fruit = prob[EDGE] + prob[CORE]
    for j in keep:
        area = float(stats[j, cv2.CC_STAT_AREA])
        x, y, bw, bh = (int(v) for v in stats[j, :4])
        # a core of radius R_c belongs to a fruit of radius R_c / 0.8: its edge band is 0.25 R_c (core_radius)
        reach = float(np.clip(0.25 * np.sqrt(area / np.pi), 1.5, 6.0)) + GROW_PX
        g = int(np.ceil(reach)) + 1
        y0, y1, x0, x1 = max(y - g, 0), min(y + bh + g, h), max(x - g, 0), min(x + bw + g, w)
        mine = comp[y0:y1, x0:x1] == j
        m = ((owner[y0:y1, x0:x1] == j) & fruit[y0:y1, x0:x1] & (dist[y0:y1, x0:x1] <= reach)) | mine
        if int(m.sum()) < min_area:
            continue
        full = np.zeros((h, w), bool)
        full[y0:y1, x0:x1] = m
        ys, xs = np.nonzero(m)
        box = (float(x0 + xs.min()), float(y0 + ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1))
        score = float(prob[CORE][y0:y1, x0:x1][mine].mean() * p_fruit[y0:y1, x0:x1][m].mean())
        out.append(Instance("fruit", encode_mask(full), box, score))
    return out


class UNetSeg(StemSeg):
    """Fruit, peduncle and main-stem instances from the full-resolution U-Net (module doc)."""

    name = "unet-seg"
    classes = ("fruit",) + PARTS
    requires_fruit_instances = True
    train_hint = "tomatovision train stem-seg --fruit-instances"

    def predict(self, frame) -> Instances:
        inst, _ = self.predict_with_fruit(frame)
        return inst

    def predict_with_fruit(self, frame) -> tuple[Instances, np.ndarray]:
        if not hasattr(frame, "depth"):
            raise ValueError(f"{self.name} needs an RGBDFrame (an RGB-only image has depth 0)")
        p = self.probabilities(frame)
        label = p.argmax(0)
        out = fruit_instances(p, label, self.min_area)
        for i in instances_from_probs(p, self.min_area, label=label):
            out.append(i)
        return out, label >= EDGE
