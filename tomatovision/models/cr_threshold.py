"""``cr-threshold``: the colour segmentation of hybrid-visual-servo-cherry-tomato.txt, section 2.3.

RGB -> YCrCb, keep the Cr channel (the red offset, so only ripe fruit respond), smooth it, keep pixels whose
Cr lies in [cr_min, cr_max] (OpenCV ``inRange``), clean the mask by morphological opening and closing, then
take the outer contours (``findContours``) as fruit. Touching fruit form one blob; ``split=True`` cuts it
by a watershed on the distance transform seeded at its local maxima (one per fruit centre).
No learning and no weights. Green fruit are expected misses. ``score`` is the instance's solidity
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

    def __init__(self, weights=None, cr_min: int = 140, cr_max: int = 255, blur: int = 5, open_px: int = 5,
                 close_px: int = 7, min_area: int = 60, split: bool = True, min_peak_px: float = 4.0,
                 peak_window: int = 15, score_threshold: float = 0.5, score_min: float = 0.0):
        if weights is not None:
            raise ValueError("cr-threshold has no weights (it does not learn); pass weights=None")
        if not 0 <= cr_min <= cr_max <= 255:
            raise ValueError(f"need 0 <= cr_min <= cr_max <= 255, got {cr_min}, {cr_max}")
        self.cr_min, self.cr_max, self.blur = cr_min, cr_max, blur
        self.open_px, self.close_px, self.min_area = open_px, close_px, min_area
        self.split, self.min_peak_px, self.peak_window = split, min_peak_px, peak_window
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
        markers = markers.astype(np.int32)
        # a blob without a peak (thin or small) keeps one marker of its own
        for lab in range(1, n):
            comp = labels == lab
            if not markers[comp].any():
                n_peaks += 1
                markers[comp] = n_peaks
        markers[mask == 0] = -1  # outside the mask: never flooded into
        ws = np.zeros((*mask.shape, 3), np.uint8)
        ws[..., 0] = np.clip(255 - dt * (255.0 / max(float(dt.max()), 1.0)), 0, 255).astype(np.uint8)
        ws[..., 1] = ws[..., 2] = ws[..., 0]
        markers[markers == -1] = 0
        markers[mask == 0] = n_peaks + 1  # background marker
        cv2.watershed(ws, markers)
        markers[(markers == n_peaks + 1) | (markers == -1) | (mask == 0)] = 0
        return markers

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
            filled &= region | (cv2.dilate(region, np.ones((3, 3), np.uint8)) & (labels == 0).astype(np.uint8))
            area = int(filled.sum())
            if area < self.min_area:
                continue
            hull = cv2.contourArea(cv2.convexHull(c))
            score = float(np.clip(cv2.contourArea(c) / hull, 0.0, 1.0)) if hull > 0 else 0.0
            if score >= self.score_min:
                out.append(Instance.from_mask("fruit", filled.astype(bool), score=score,
                                              attributes={"contour_px": int(len(c))}))
        out.items.sort(key=lambda i: -i.score)
        return out
