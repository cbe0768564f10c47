"""The one matcher: predictions to ground truth, greedy in decreasing score order, one-to-one (COCO's rule).

:func:`greedy_match` is the rule on an IoU matrix; :func:`match_image` applies it per class to COCO-style dicts
(precision / recall, PR curves, the confusion matrix; an *ignored* ground truth, ``iscrowd`` or ``ignore``, is a
region: a prediction covering it, intersection over the prediction's area >= the threshold, is dropped, neither
a hit nor a false positive); :func:`matched_masks` to the fruits of a frame (which mask each ground-truth fruit is
scored with under ``--masks MODEL``). IoUs are pycocotools' ``maskUtils.iou`` on boxes or RLEs, so no mask is
decoded to match; every mask is decoded at most once per frame (:class:`FrameMasks`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pycocotools import mask as mask_utils

from .instances import Instance, Instances, coco_rle, decode_mask

IOU_THRESHOLD = 0.5


def _rle(inst: Instance) -> dict:
    return coco_rle(inst.rle)


def mask_iou(pred: list[Instance], gt: list[Instance]) -> np.ndarray:
    """(len(pred), len(gt)) mask IoU matrix of Instances (pycocotools, no crowd regions)."""
    if not pred or not gt:
        return np.zeros((len(pred), len(gt)))
    return np.asarray(mask_utils.iou([_rle(p) for p in pred], [_rle(g) for g in gt], [0] * len(gt)), float)


def box_iou(pred: list[Instance], gt: list[Instance]) -> np.ndarray:
    """(len(pred), len(gt)) box IoU matrix of Instances (pycocotools, no crowd regions)."""
    if not pred or not gt:
        return np.zeros((len(pred), len(gt)))
    return np.asarray(mask_utils.iou([list(map(float, p.bbox)) for p in pred], [list(map(float, g.bbox)) for g in gt],
                                     [0] * len(gt)), float)


def _regions(items: list[dict], iou_type: str):
    if iou_type == "bbox":
        return [list(map(float, it["bbox"])) for it in items]
    return [coco_rle(it["segmentation"]) for it in items]


def iou_matrix(dts: list[dict], gts: list[dict], iou_type: str = "bbox", crowd: list[bool] | None = None):
    """(n_dt, n_gt) IoU of COCO-style dicts (for a crowd gt: intersection over the prediction's area)."""
    if not dts or not gts:
        return np.zeros((len(dts), len(gts)))
    crowd = [False] * len(gts) if crowd is None else crowd
    return np.asarray(mask_utils.iou(_regions(dts, iou_type), _regions(gts, iou_type), [int(c) for c in crowd]))


def greedy_match(iou: np.ndarray, scores, threshold: float = IOU_THRESHOLD, ignore=None):
    """One-to-one matches (pred index, gt index, IoU): predictions by decreasing score (stable), each to the
    unmatched, not ignored ground truth of highest IoU (the first on ties), kept when that IoU >= ``threshold``.

    With ``ignore`` (a bool per ground truth: crowd regions) returns ``(matches, dropped)``: ``dropped`` the
    unmatched predictions that cover an ignored region (IoU >= threshold), neither hits nor false positives."""
    iou = np.asarray(iou, float)
    scores = np.asarray(scores, float)
    if iou.ndim != 2 or iou.shape[0] != len(scores):
        raise ValueError(f"iou {iou.shape} must be (len(scores)={len(scores)}, n_gt)")
    ign = np.zeros(iou.shape[1], bool) if ignore is None else np.asarray(ignore, bool)
    free = ~ign
    out, dropped = [], []
    for i in np.argsort(-scores, kind="stable"):
        cand = np.where(free, iou[i], -1.0)
        j = int(np.argmax(cand)) if cand.size else 0
        if cand.size and cand[j] >= threshold:
            free[j] = False
            out.append((int(i), j, float(cand[j])))
        elif ign.any() and bool((iou[i][ign] >= threshold).any()):
            dropped.append(int(i))
    return out if ignore is None else (out, dropped)


@dataclass
class Matches:
    """Per prediction: score, class, hit; per ground truth: class, best matching score (or None), attributes."""

    dt_score: list[float] = field(default_factory=list)
    dt_class: list[str] = field(default_factory=list)
    dt_hit: list[bool] = field(default_factory=list)
    gt_class: list[str] = field(default_factory=list)
    gt_score: list[float | None] = field(default_factory=list)
    gt_attrs: list[dict] = field(default_factory=list)

    def extend(self, other: "Matches") -> None:
        for k in self.__dataclass_fields__:
            getattr(self, k).extend(getattr(other, k))

    merge = extend  # the engine merges evaluator states with ``merge``


def match_image(gts: list[dict], dts: list[dict], iou_type: str = "bbox", iou_thr: float = IOU_THRESHOLD) -> Matches:
    """Match one image's predictions (dicts with ``class_name, score, bbox, segmentation``) to its ground
    truth (``class_name, bbox, segmentation, iscrowd|ignore, attributes``), class by class (:func:`greedy_match`)."""
    out = Matches()
    for cls in sorted({d["class_name"] for d in dts} | {g["class_name"] for g in gts}):
        g = [x for x in gts if x["class_name"] == cls]
        d = [x for x in dts if x["class_name"] == cls]
        ign = [bool(x.get("iscrowd") or x.get("ignore")) for x in g]
        scores = [float(x["score"]) for x in d]
        pairs, dropped = greedy_match(iou_matrix(d, g, iou_type, ign).reshape(len(d), len(g)), scores, iou_thr,
                                      ignore=ign)
        hit = {i: j for i, j, _ in pairs}
        best = {j: scores[i] for i, j, _ in pairs}
        skip = set(dropped)
        for i in np.argsort(-np.asarray(scores, float), kind="stable"):
            if int(i) in skip:
                continue
            out.dt_score.append(scores[i])
            out.dt_class.append(cls)
            out.dt_hit.append(int(i) in hit)
        for j, x in enumerate(g):
            if not ign[j]:
                out.gt_class.append(cls)
                out.gt_score.append(best.get(j))
                out.gt_attrs.append(dict(x.get("attributes") or {}))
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
    predictions: Instances | None = None  # the model's raw predictions of the frame (None for gt)
    latency_s: float | None = None  # the model's predict() time on this frame (after a warm-up call)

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
