"""COCO detection / segmentation metrics (AP, AP50, AP75, per class, per size) with faster-coco-eval,
or pycocotools (``backend="pycocotools"``), which gives the same numbers on the same predictions.

COCO's -1 ("undefined": no ground truth for that class or size) becomes None, never NaN.
"""
from __future__ import annotations

import contextlib
import io

import numpy as np

from ..instances import Instances, encode_mask

BACKENDS = ("faster-coco-eval", "pycocotools")
IOU_TYPES = ("bbox", "segm")
SIZES = ("small", "medium", "large")
# indices of COCOeval.stats (12 numbers, maxDets 1/10/100)
STATS = ("AP", "AP50", "AP75", "APs", "APm", "APl", "AR1", "AR10", "AR100", "ARs", "ARm", "ARl")


def results_from_instances(image_id: int, instances: Instances, cat_ids: dict[str, int]) -> list[dict]:
    """COCO results records (``image_id, category_id, bbox, score, segmentation`` RLE with str counts) of one
    image's predictions, using the dataset's own category ids ``cat_ids`` (class name -> id)."""
    out = []
    for inst in instances:
        if inst.class_name not in cat_ids:
            continue
        rle = inst.rle if isinstance(inst.rle.get("counts"), str) else encode_mask(inst.mask)
        out.append({"image_id": int(image_id), "category_id": int(cat_ids[inst.class_name]),
                    "bbox": [float(b) for b in inst.bbox], "score": float(inst.score),  # exact: replays equal
                    "segmentation": {"size": list(rle["size"]), "counts": rle["counts"]}})
    return out


def _for_iou_type(results: list[dict], iou_type: str) -> list[dict]:
    """Keep only the field the iou type scores, so that loadRes derives area from it (mask area for segm)."""
    drop = "segmentation" if iou_type == "bbox" else "bbox"
    out = []
    for r in results:
        r = {k: v for k, v in r.items() if k != drop and k not in ("area", "id")}
        if iou_type == "segm" and isinstance(r["segmentation"].get("counts"), str):
            r["segmentation"] = dict(r["segmentation"])
        out.append(r)
    return out


_ANN_KEYS = ("id", "image_id", "category_id", "area", "ignore")  # what the COCO evaluators read (+ bbox, segm)


def _prepare_gt(gt: dict, cat_ids=None) -> dict:
    """A copy of the annotations of ``cat_ids`` with ``iscrowd`` and ``area`` on each, only the keys COCO reads.

    New dicts per image, category, annotation and segmentation (the evaluators write ``ignore`` and replace
    ``segmentation`` in them); their values (numbers, RLE strings) are immutable and shared, not deep-copied."""
    g = {"images": [dict(im) for im in gt["images"]], "categories": [dict(c) for c in gt["categories"]],
         "annotations": []}
    keep = None if cat_ids is None else set(cat_ids)
    for a in gt["annotations"]:
        if keep is not None and a["category_id"] not in keep:
            continue  # a category not evaluated: COCOeval would skip it anyway (params.catIds)
        b = {k: a[k] for k in _ANN_KEYS if k in a}
        b["iscrowd"] = a.get("iscrowd", 0)
        b["bbox"] = list(a["bbox"])
        if "area" not in a:
            b["area"] = float(a["bbox"][2] * a["bbox"][3])
        seg = a.get("segmentation")
        if isinstance(seg, dict):
            b["segmentation"] = {"size": list(seg["size"]), "counts": seg["counts"]}
        elif isinstance(seg, list):
            b["segmentation"] = [list(p) for p in seg]
        if isinstance(a.get("attributes"), dict):
            b["attributes"] = dict(a["attributes"])
        g["annotations"].append(b)
    return g


def _coco_objects(gt: dict, results: list[dict], backend: str):
    if backend == "pycocotools":
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval as Eval

        def make(d):
            c = COCO()
            c.dataset = d
            with contextlib.redirect_stdout(io.StringIO()):
                c.createIndex()
            return c
    elif backend == "faster-coco-eval":
        from faster_coco_eval import COCO
        from faster_coco_eval import COCOeval_faster as Eval

        def make(d):
            with contextlib.redirect_stdout(io.StringIO()):
                return COCO(d)
    else:
        raise ValueError(f"unknown COCO backend {backend!r}; known: {BACKENDS}")
    g = make(gt)
    if results:
        with contextlib.redirect_stdout(io.StringIO()):
            d = g.loadRes(results)  # fresh dicts (_for_iou_type): loadRes writes area / id into them
    else:  # loadRes cannot take an empty list: an empty result set scores 0 wherever there is ground truth
        d = make({"images": gt["images"], "categories": gt["categories"], "annotations": []})
    return g, d, Eval


def _none(x: float) -> float | None:
    x = float(x)
    return None if x < 0 or not np.isfinite(x) else round(x, 6)


def _ap_from_precision(p: np.ndarray) -> float | None:
    """Mean of COCO's precision array over its defined (> -1) entries; None when there are none."""
    p = p[p > -1]
    return None if p.size == 0 else round(float(p.mean()), 6)


def coco_evaluate(gt: dict, results: list[dict], iou_type: str = "bbox", cat_ids: list[int] | None = None,
                  backend: str = "faster-coco-eval") -> dict:
    """COCO AP / AR of ``results`` against the COCO dict ``gt``, over the categories ``cat_ids`` (default all).

    Returns ``AP, AP50, AP75, APs, APm, APl, AR1, AR10, AR100, ARs, ARm, ARl``, ``per_class`` (name -> AP,
    AP50, AP75, n_gt), ``per_size`` (small / medium / large -> AP, AR) and counts; None where undefined.
    """
    if iou_type not in IOU_TYPES:
        raise ValueError(f"iou_type must be one of {IOU_TYPES}, got {iou_type!r}")
    cats = {c["id"]: c["name"] for c in gt["categories"]}
    ids = sorted(cats) if cat_ids is None else [int(c) for c in cat_ids]
    unknown = [c for c in ids if c not in cats]
    if unknown:
        raise ValueError(f"category ids {unknown} are not in the ground truth's categories {cats}")
    g_dict = _prepare_gt(gt, ids)
    res = [r for r in _for_iou_type(results, iou_type) if r["category_id"] in ids]
    g, d, Eval = _coco_objects(g_dict, res, backend)
    ev = Eval(g, d, iou_type)
    ev.params.catIds = ids
    if hasattr(ev, "rle_iou_max_workers"):  # per-image IoUs are small: threads cost more than they give
        ev.rle_iou_max_workers = 1
    ev.params.imgIds = sorted(im["id"] for im in g_dict["images"])
    with contextlib.redirect_stdout(io.StringIO()):
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    stats = list(ev.stats)[:12]
    out = {k: _none(v) for k, v in zip(STATS, stats)}
    prec = np.asarray(ev.eval["precision"])  # [T, R, K, A, M]; A: all/small/medium/large; M: maxDets 1/10/100
    iou_thr = np.asarray(ev.params.iouThrs)
    t50, t75 = int(np.argmin(abs(iou_thr - 0.5))), int(np.argmin(abs(iou_thr - 0.75)))
    n_gt = {c: 0 for c in ids}
    for a in g_dict["annotations"]:
        if a["category_id"] in n_gt and not a.get("iscrowd", 0):
            n_gt[a["category_id"]] += 1
    out["per_class"] = {}
    for k, c in enumerate(ids):
        out["per_class"][cats[c]] = {"AP": _ap_from_precision(prec[:, :, k, 0, -1]),
                                     "AP50": _ap_from_precision(prec[t50, :, k, 0, -1]),
                                     "AP75": _ap_from_precision(prec[t75, :, k, 0, -1]), "n_gt": n_gt[c]}
    out["per_size"] = {s: {"AP": out[f"AP{s[0]}"], "AR": out[f"AR{s[0]}"]} for s in SIZES}
    out["n_images"] = len(g_dict["images"])
    out["n_gt"] = int(sum(n_gt.values()))
    out["n_dt"] = len(res)
    out["backend"] = backend
    return out


def not_scored(reason: str, classes) -> dict:
    """The shape of ``coco_evaluate``'s result with every figure None and ``not_scored`` giving the reason
    (e.g. mask metrics on a box-only dataset): readers see 'undefined', never a 0."""
    out = {k: None for k in STATS}
    out["per_class"] = {c: {"AP": None, "AP50": None, "AP75": None, "n_gt": None} for c in classes}
    out["per_size"] = {s: {"AP": None, "AR": None} for s in SIZES}
    out.update(n_images=None, n_gt=None, n_dt=None, backend=None, not_scored=reason)
    return out
