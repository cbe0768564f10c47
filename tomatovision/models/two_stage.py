"""``two-stage``: fruit instances from a fruit model (faster-rcnn by default) and peduncle / main-stem instances
from ``stem-seg``, in one ``predict`` so that every consumer (COCO scoring, the estimators) sees one model.
With a stem-seg that labels fruit pixels, a detector's box masks become fruit masks (:func:`refine_box_mask`).

The parts' scores are mapped monotonically so that stem-seg's operating threshold lands on this model's:
one ``score_threshold`` then serves both, and each class's ranking (its AP) is unchanged. The default operating
threshold, ``E2E_THRESHOLD``, was chosen on tomato-synth-v1 **val** for the estimators fed by these masks
(sweep-3d mean accuracy 0.595 at faster-rcnn's own 0.978, 0.684 at 0.7, 0.694 at 0.5, 0.714 at 0.3, 0.732 at
0.1): the approach rules need every fruit found more than a precise one.
"""
from __future__ import annotations

import numpy as np

from ..frame import RGBDFrame
from ..instances import Instance, Instances, encode_mask
from .base import Model


E2E_THRESHOLD = 0.1


def remap(score: float, src: float, dst: float) -> float:
    """Piecewise-linear, increasing map of [0, 1] onto itself taking ``src`` to ``dst``."""
    if score >= src:
        return dst + (score - src) * (1.0 - dst) / max(1.0 - src, 1e-9)
    return score * dst / max(src, 1e-9)


MIN_FILL = 0.3  # a refined mask must cover this share of its box, else the box mask is kept


def refine_box_mask(inst: Instance, fruit_px: np.ndarray) -> Instance:
    """A detector's box-mask fruit as the largest 8-connected blob of stem-seg's fruit pixels inside its box
    (the box mask itself when that blob covers less than ``MIN_FILL`` of the box)."""
    import cv2

    h, w = fruit_px.shape
    x, y, bw, bh = inst.bbox
    x0, y0 = max(int(np.floor(x)), 0), max(int(np.floor(y)), 0)
    x1, y1 = min(int(np.ceil(x + bw)), w), min(int(np.ceil(y + bh)), h)
    if x1 <= x0 or y1 <= y0:
        return inst
    crop = fruit_px[y0:y1, x0:x1].astype(np.uint8)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(crop, connectivity=8)
    if n <= 1:
        return inst
    j = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[j, cv2.CC_STAT_AREA] < MIN_FILL * (x1 - x0) * (y1 - y0):
        return inst
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = comp == j
    return Instance("fruit", encode_mask(m), inst.bbox, inst.score,
                    attributes={**inst.attributes, "mask_from": "box & stem-seg fruit pixels"})


EXTRA_MAX_IOU = 0.3  # an extra model's fruit is added where no detector box overlaps it more than this


def add_missed(fruits: list[Instance], extra: list[Instance], src: float, dst: float) -> list[Instance]:
    """``fruits`` plus the ``extra`` fruits no box of ``fruits`` overlaps by more than ``EXTRA_MAX_IOU``, their
    scores mapped (:func:`remap`) from the extra model's threshold ``src`` to ``dst``."""
    from ..matching import box_iou

    out = list(fruits)
    overlap = box_iou(extra, fruits)
    for e, row in zip(extra, overlap):
        if not (row > EXTRA_MAX_IOU).any():
            out.append(Instance("fruit", e.rle, e.bbox, remap(float(e.score), src, dst),
                                attributes={**e.attributes, "mask_from": "extra fruit model"}))
    return out


class TwoStage(Model):
    """Fruits from ``fruit`` (a model name), peduncles and main stems from stem-seg (module doc)."""

    name = "two-stage"
    classes = ("fruit", "peduncle", "main_stem")

    def __init__(self, weights=None, fruit: str = "faster-rcnn", fruit_weights=None, score_threshold=None,
                 extra_fruit: str | None = None, extra_weights=None):
        from . import get

        self.fruit_model = get(fruit, weights=fruit_weights)
        self.parts_model = get("stem-seg", weights=weights)
        self.extra_model = get(extra_fruit, weights=extra_weights) if extra_fruit else None
        self.score_threshold = float(E2E_THRESHOLD if score_threshold is None else score_threshold)
        self.threshold_source = "two_stage.E2E_THRESHOLD (tuned on tomato-synth-v1 val)" if score_threshold is None \
            else "given"
        self.device = getattr(self.fruit_model, "device", "cpu")

    def describe(self) -> dict:
        return {"name": self.name, "classes": list(self.classes), "score_threshold": self.score_threshold,
                "fruit": self.fruit_model.describe(), "parts": self.parts_model.describe(),
                "parts_score_map": f"stem-seg {self.parts_model.score_threshold:g} -> {self.score_threshold:g}"}

    def predict(self, frame: RGBDFrame) -> Instances:
        fruits = self.fruit_model.predict(frame)
        parts, fruit_px = self.parts_model.predict_with_fruit(frame)
        out = Instances(image_size=tuple(frame.depth.shape))
        found = [refine_box_mask(i, fruit_px) if fruit_px is not None else i for i in fruits if i.class_name == "fruit"]
        if self.extra_model is not None:
            more = [i for i in self.extra_model.predict(frame) if i.class_name == "fruit"]
            found = add_missed(found, more, self.extra_model.score_threshold, self.score_threshold)
        for i in found:
            out.append(i)
        src, dst = self.parts_model.score_threshold, self.score_threshold
        for i in parts:
            out.append(Instance(i.class_name, i.rle, i.bbox, remap(float(i.score), src, dst), attributes=i.attributes))
        return out
