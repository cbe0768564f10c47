"""``cr-threshold``: the colour segmentation of hybrid-visual-servo-cherry-tomato.txt, section 2.3.

RGB -> YCrCb, keep the Cr channel (the red offset, so only ripe fruit respond), smooth it, keep pixels whose
Cr lies in [cr_min, cr_max] (OpenCV ``inRange``), clean the mask by morphological opening and closing, then
take the outer contours (``findContours``) as fruit. Touching fruit form one blob; ``split=True`` cuts it
by a watershed of the distance transform seeded at its local maxima (one per fruit centre).
No learning and no weights; the default Cr range [155, 255] was chosen on tomato-synth-v1 val (best red-fruit
mask AP50 of 145..165 in steps of 5). Green fruit are expected misses. ``score`` is the instance's solidity
(area / convex-hull area): round blobs rank above ragged ones.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..frame import RGBDFrame
from ..instances import Instance, Instances
from .base import Model, as_rgb


class CrThreshold(Model):
    """Cr-range threshold + morphology + contours (+ optional distance-transform watershed split)."""

    name = "cr-threshold"
    classes = ("fruit",)

    def __init__(self, weights=None, cr_min: int = 155, cr_max: int = 255, blur: int = 5, open_px: int = 5,
                 close_px: int = 7, min_area: int = 60, split: bool = True, min_peak_px: float = 4.0,
                 peak_window: int = 15, saddle_ratio: float = 0.8, score_threshold: float = 0.5, score_min: float = 0.0):
        if weights is not None:
            raise ValueError("cr-threshold has no weights (it does not learn); pass weights=None")
        if not 0 <= cr_min <= cr_max <= 255:
            raise ValueError(f"need 0 <= cr_min <= cr_max <= 255, got {cr_min}, {cr_max}")
        self.cr_min, self.cr_max, self.blur = cr_min, cr_max, blur
        self.open_px, self.close_px, self.min_area = open_px, close_px, min_area
        self.split, self.min_peak_px, self.peak_window = split, min_peak_px, peak_window
        self.saddle_ratio = saddle_ratio
        self.score_threshold, self.score_min = score_threshold, score_min
        self.weights_path = None

    def binary_mask(self, rgb: np.ndarray) -> np.ndarray:
        """The cleaned Cr-range mask (uint8 0/1)."""
        cr = cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb)[..., 1]
        if self.blur > 1:
            cr = cv2.GaussianBlur(cr, (self.blur | 1, self.blur | 1), 0)
        m = cv2.inRange(cr, self.cr_min, self.cr_max)
        if self.open_px > 1:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (self.open_px,) * 2))
        if self.close_px > 1:
            m = cv2.morphologyEx(m, cv2.MORPH_CLOSE,
                                 cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (self.close_px,) * 2))
        return (m > 0).astype(np.uint8)

    def regions(self, mask: np.ndarray) -> np.ndarray:
        """Label image (int32, 0 = background): one label per blob, or per watershed cell when ``split``."""
        n, labels = cv2.connectedComponents(mask, connectivity=8)
        if not self.split or n <= 1:
            return labels.astype(np.int32)
        dt = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (self.peak_window,) * 2)
        peaks = ((dt >= cv2.dilate(dt, k) - 1e-3) & (dt >= self.min_peak_px)).astype(np.uint8)
        n_peaks, markers = cv2.connectedComponents(peaks, connectivity=8)
        markers = merge_shallow_peaks(markers.astype(np.int32), dt, self.saddle_ratio)
        n_peaks = int(markers.max())
        # a blob without a peak (thin or small) keeps one marker of its own
        for lab in range(1, n):
            comp = labels == lab
            if not markers[comp].any():
                n_peaks += 1
                markers[comp] = n_peaks
        return flood(markers, dt, mask > 0)

    def predict(self, frame: RGBDFrame | np.ndarray) -> Instances:
        """One ``fruit`` instance per contour region of at least ``min_area`` pixels."""
        rgb = as_rgb(frame)
        h, w = rgb.shape[:2]
        labels = self.regions(self.binary_mask(rgb))
        out = Instances(image_size=(h, w))
        for lab in np.unique(labels):
            if lab <= 0:
                continue
            region = (labels == lab).astype(np.uint8)
            contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            c = max(contours, key=cv2.contourArea)
            filled = np.zeros((h, w), np.uint8)
            cv2.drawContours(filled, [c], -1, 1, thickness=cv2.FILLED)
            filled = filled.astype(bool) & ((labels == lab) | (labels == 0))  # holes filled, neighbours kept
            area = int(filled.sum())
            if area < self.min_area:
                continue
            hull = cv2.contourArea(cv2.convexHull(c))
            score = float(np.clip(cv2.contourArea(c) / hull, 0.0, 1.0)) if hull > 0 else 0.0
            if score >= self.score_min:
                out.append(Instance.from_mask("fruit", filled, score=score,
                                              attributes={"contour_px": int(len(c))}))
        out.items.sort(key=lambda i: -i.score)
        return out


def flood(markers: np.ndarray, dt: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Marker-controlled watershed of the inverted distance transform, by level sets: from the highest
    distance down (1 px steps), each cell grows into the unlabelled mask pixels at or above the level."""
    lab = np.where(mask, markers, 0).astype(np.float32)
    k = np.ones((3, 3), np.uint8)
    for t in np.arange(np.ceil(float(dt.max())), -1.0, -1.0):
        free = mask & (dt >= t) & (lab == 0)
        while free.any():
            grown = cv2.dilate(lab, k)  # the largest neighbouring label
            new = free & (grown > 0)
            if not new.any():
                break
            lab[new] = grown[new]
            free &= ~new
    return lab.astype(np.int32)


def merge_shallow_peaks(markers: np.ndarray, dt: np.ndarray, ratio: float) -> np.ndarray:
    """Merge distance-transform peaks joined by a straight path whose distance never drops below ``ratio``
    times the lower peak's (one fruit with a ridge, not two touching fruit); labels are renumbered 1..n."""
    n = int(markers.max())
    if n <= 1:
        return markers
    cents = []
    for lab in range(1, n + 1):
        ys, xs = np.nonzero(markers == lab)
        k = int(np.argmax(dt[ys, xs]))
        cents.append((ys[k], xs[k], float(dt[ys[k], xs[k]])))
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            (yi, xi, di), (yj, xj, dj) = cents[i], cents[j]
            steps = int(np.hypot(yi - yj, xi - xj)) + 2
            ys = np.rint(np.linspace(yi, yj, steps)).astype(int)
            xs = np.rint(np.linspace(xi, xj, steps)).astype(int)
            if dt[ys, xs].min() >= ratio * min(di, dj):
                parent[find(i)] = find(j)
    roots = {r: k + 1 for k, r in enumerate(sorted({find(i) for i in range(n)}))}
    lut = np.zeros(n + 1, np.int32)
    for i in range(n):
        lut[i + 1] = roots[find(i)]
    return lut[markers]
