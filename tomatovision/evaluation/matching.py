"""Which mask each ground-truth fruit is scored with: its own (``--masks gt``) or a model's matched instance.

Matching (``--masks MODEL``): predicted fruit instances scoring at least the model's operating threshold are
taken in decreasing score order; each is matched to the still-unmatched ground-truth fruit of highest mask IoU
if that IoU is >= 0.5 (greedy, one-to-one, as COCO's evaluation matches detections). IoUs come from
pycocotools on the RLEs, so no mask is decoded to match. Every mask is decoded at most once per frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pycocotools import mask as mask_utils

from ..instances import Instance, Instances, coco_rle, decode_mask

IOU_THRESHOLD = 0.5


def _rle(inst: Instance) -> dict:
    return coco_rle(inst.rle)


def mask_iou(pred: list[Instance], gt: list[Instance]) -> np.ndarray:
    """(len(pred), len(gt)) mask IoU matrix (pycocotools, no crowd regions)."""
    if not pred or not gt:
        return np.zeros((len(pred), len(gt)))
    return np.asarray(mask_utils.iou([_rle(p) for p in pred], [_rle(g) for g in gt], [0] * len(gt)), float)


def greedy_match(iou: np.ndarray, scores, threshold: float = IOU_THRESHOLD) -> list[tuple[int, int, float]]:
    """One-to-one matches (pred index, gt index, IoU): predictions by decreasing score (stable), each to the
    unmatched ground truth of highest IoU, kept when that IoU >= ``threshold``."""
    iou = np.asarray(iou, float)
    scores = np.asarray(scores, float)
    if iou.ndim != 2 or iou.shape[0] != len(scores):
        raise ValueError(f"iou {iou.shape} must be (len(scores)={len(scores)}, n_gt)")
    free = np.ones(iou.shape[1], bool)
    out = []
    for i in np.argsort(-scores, kind="stable"):
        if not free.any():
            break
        cand = np.where(free, iou[i], -1.0)
        j = int(np.argmax(cand))
        if cand[j] >= threshold:
            free[j] = False
            out.append((int(i), j, float(cand[j])))
    return out


@dataclass
class FruitMask:
    """The mask a ground-truth fruit is scored with (None when no prediction matched it)."""

    fruit_id: int
    mask: np.ndarray | None
    bbox: tuple[float, float, float, float] | None
    iou: float | None = None  # with the ground-truth mask (1.0 for gt)
    score: float | None = None  # the prediction's score (None for gt)

    @property
    def matched(self) -> bool:
        return self.mask is not None


@dataclass
class FrameMasks:
    """Decoded fruit masks per ground-truth fruit and the peduncle class mask of one frame, decoded lazily once.

    source: "gt" or the model's name. ``n_unmatched_predictions``: predicted fruits above the threshold that
    matched no ground-truth fruit (false positives, reported).
    """

    source: str
    image_size: tuple[int, int]
    _fruit: dict[int, Instance | None]
    _iou: dict[int, float] = field(default_factory=dict)
    _parts: dict[str, list[Instance]] = field(default_factory=dict)  # non-fruit instances by class
    n_predictions: int = 0
    n_unmatched_predictions: int = 0
    _gt: dict[int, Instance] = field(default_factory=dict)
    _cache: dict = field(default_factory=dict)

    def fruit(self, fruit_id: int) -> FruitMask:
        """The scoring mask of a ground-truth fruit (decoded on first use)."""
        key = ("fruit", fruit_id)
        if key not in self._cache:
            inst = self._fruit.get(fruit_id)
            if inst is None:
                self._cache[key] = FruitMask(fruit_id, None, None)
            else:
                self._cache[key] = FruitMask(fruit_id, decode_mask(inst.rle), tuple(inst.bbox),
                                             self._iou.get(fruit_id, 1.0), inst.score)
        return self._cache[key]

    def gt_fruit(self, fruit_id: int) -> np.ndarray | None:
        """The ground-truth mask of a fruit (shared with :meth:`fruit` when the source is gt)."""
        if self.source == "gt":
            fm = self.fruit(fruit_id)
            return fm.mask
        key = ("gt", fruit_id)
        if key not in self._cache:
            inst = self._gt.get(fruit_id)
            self._cache[key] = None if inst is None else decode_mask(inst.rle)
        return self._cache[key]

    def class_mask(self, names=("peduncle",)) -> np.ndarray:
        """Union of the instances of the classes ``names`` (bool (H, W)), merged as RLE and decoded once."""
        key = ("class", tuple(sorted(names)))
        if key not in self._cache:
            rles = [_rle(p) for n in key[1] for p in self._parts.get(n, [])]
            if not rles:
                self._cache[key] = np.zeros(self.image_size, bool)
            else:
                self._cache[key] = mask_utils.decode(mask_utils.merge(rles, intersect=False)).astype(bool)
        return self._cache[key]

    def peduncle(self) -> np.ndarray:
        """Union of the peduncle instances."""
        return self.class_mask(("peduncle",))


def gt_masks(instances: Instances) -> FrameMasks:
    """Scoring masks from the ground truth itself."""
    fruits = {i.fruit_id: i for i in instances.of_class("fruit") if i.fruit_id is not None}
    return FrameMasks("gt", _size(instances), dict(fruits), {}, _by_class(instances), _gt=dict(fruits))


def matched_masks(instances: Instances, predictions: Instances, *, source: str = "model",
                  score_threshold: float = 0.5, iou_threshold: float = IOU_THRESHOLD) -> FrameMasks:
    """Scoring masks from a model's predictions matched to the ground-truth fruits (module doc).

    Predictions below ``score_threshold`` are ignored; a prediction with no score counts as score 1.
    Class masks (peduncle, main stem) are the unions of the predicted instances above the threshold.
    """
    gt = [i for i in instances.of_class("fruit") if i.fruit_id is not None]
    keep = [p for p in predictions if (1.0 if p.score is None else float(p.score)) >= score_threshold]
    pred = [p for p in keep if p.class_name == "fruit"]
    scores = [1.0 if p.score is None else float(p.score) for p in pred]
    pairs = greedy_match(mask_iou(pred, gt), scores, iou_threshold)
    fruit: dict[int, Instance | None] = {g.fruit_id: None for g in gt}
    ious = {}
    for i, j, iou in pairs:
        fruit[gt[j].fruit_id] = pred[i]
        ious[gt[j].fruit_id] = iou
    size = _size(instances) if instances.image_size else _size(predictions)
    return FrameMasks(source, size, fruit, ious, _by_class(keep), len(pred), len(pred) - len(pairs),
                      _gt={g.fruit_id: g for g in gt})


def _by_class(instances) -> dict[str, list[Instance]]:
    out: dict[str, list[Instance]] = {}
    for i in instances:
        if i.class_name != "fruit":
            out.setdefault(i.class_name, []).append(i)
    return out


def _size(instances: Instances) -> tuple[int, int]:
    if instances.image_size is not None:
        return tuple(instances.image_size)
    for i in instances:
        return tuple(int(x) for x in i.rle["size"])
    raise ValueError("cannot tell the image size: instances have no image_size and no mask")
