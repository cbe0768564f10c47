"""Greedy score-ordered matching of predictions to ground truth (COCO's rule) at one IoU threshold.

Used by precision / recall, PR curves and the confusion matrix. IoU is pycocotools' ``maskUtils.iou`` on
boxes (``bbox``) or RLE masks (``segm``); an *ignored* ground truth (``iscrowd`` or ``ignore``) is a
region: a prediction covering it (intersection over the prediction's area >= the threshold) is dropped,
neither a hit nor a false positive.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pycocotools import mask as mask_utils

from ..instances import coco_rle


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


def _rles(items: list[dict], iou_type: str):
    if iou_type == "bbox":
        return [list(map(float, it["bbox"])) for it in items]
    return [coco_rle(it["segmentation"]) for it in items]


def iou_matrix(dts: list[dict], gts: list[dict], iou_type: str = "bbox", crowd: list[bool] | None = None):
    """(n_dt, n_gt) IoU (for a crowd gt: intersection over the prediction's area)."""
    if not dts or not gts:
        return np.zeros((len(dts), len(gts)))
    crowd = [False] * len(gts) if crowd is None else crowd
    return np.asarray(mask_utils.iou(_rles(dts, iou_type), _rles(gts, iou_type), [int(c) for c in crowd]))


def match_image(gts: list[dict], dts: list[dict], iou_type: str = "bbox", iou_thr: float = 0.5) -> Matches:
    """Match one image's predictions (dicts with ``class_name, score, bbox, segmentation``) to its ground
    truth (``class_name, bbox, segmentation, iscrowd|ignore, attributes``), class by class, best score first."""
    out = Matches()
    for cls in sorted({d["class_name"] for d in dts} | {g["class_name"] for g in gts}):
        g = [x for x in gts if x["class_name"] == cls]
        d = sorted((x for x in dts if x["class_name"] == cls), key=lambda x: -x["score"])
        ign = [bool(x.get("iscrowd") or x.get("ignore")) for x in g]
        iou = iou_matrix(d, g, iou_type, ign)
        taken = [False] * len(g)
        best = [None] * len(g)
        for i, det in enumerate(d):
            cand = [j for j in range(len(g)) if not ign[j] and not taken[j] and iou[i, j] >= iou_thr]
            if cand:
                j = max(cand, key=lambda j: iou[i, j])
                taken[j], best[j] = True, float(det["score"])
                out.dt_score.append(float(det["score"]))
                out.dt_class.append(cls)
                out.dt_hit.append(True)
            elif any(ign[j] and iou[i, j] >= iou_thr for j in range(len(g))):
                continue  # covers an ignored region
            else:
                out.dt_score.append(float(det["score"]))
                out.dt_class.append(cls)
                out.dt_hit.append(False)
        for j, x in enumerate(g):
            if not ign[j]:
                out.gt_class.append(cls)
                out.gt_score.append(best[j])
                out.gt_attrs.append(dict(x.get("attributes") or {}))
    return out
