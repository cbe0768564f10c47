"""Fruit models on real photos (issue 21): a box-IoU COCO scoring of each model on a real card (box-only,
e.g. ``tomato-real-v1``) with what a small real test set needs beside it: AP50 with a 95 % interval from
resampling the images, recall at a fixed precision, the PR curve, and a gallery of the photos with the most
missed fruit (missed: red, found: green, false: yellow).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..metrics.coco import coco_evaluate
from .coco import CocoResult, _dt_items
from ..metrics.precision_recall import curve_threshold

RECALL_AT_PRECISION = 0.90
GALLERY_PNG = "misses.png"


def ap50_interval(gt: dict, records: list[dict], cat_id: int, n_resamples: int = 200, seed: int = 0,
                  level: float = 0.95) -> dict:
    """Fruit box AP50 and its percentile interval over ``n_resamples`` resamples of the images (with
    replacement; a drawn image's predictions come with it, under a fresh id)."""
    ids = [im["id"] for im in gt["images"]]
    image = {im["id"]: im for im in gt["images"]}
    by_img_gt: dict[int, list] = {}
    by_img_dt: dict[int, list] = {}
    for a in gt["annotations"]:
        by_img_gt.setdefault(a["image_id"], []).append(a)
    for r in records:
        by_img_dt.setdefault(r["image_id"], []).append(r)
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(n_resamples):
        images, anns, dets = [], [], []
        for new_id, old in enumerate(rng.choice(ids, len(ids), replace=True), start=1):
            images.append({**image[old], "id": new_id})
            anns += [{**a, "id": len(anns) + k + 1, "image_id": new_id} for k, a in enumerate(by_img_gt.get(old, []))]
            dets += [{**r, "image_id": new_id} for r in by_img_dt.get(old, [])]
        m = coco_evaluate({**gt, "images": images, "annotations": anns}, dets, "bbox", cat_ids=[cat_id])
        if m["AP50"] is not None:
            vals.append(m["AP50"])
    point = coco_evaluate(gt, records, "bbox", cat_ids=[cat_id])["AP50"]
    a = (1 - level) / 2
    lo, hi = (float(np.quantile(vals, a)), float(np.quantile(vals, 1 - a))) if len(vals) >= 10 else (None, None)
    return {"value": point, "ci95": None if lo is None else [round(lo, 4), round(hi, 4)], "n_images": len(ids),
            "method": f"percentile, {n_resamples} resamples of the images"}


def recall_at_precision(curve: dict, precision: float = RECALL_AT_PRECISION) -> dict:
    """The most recall a score threshold gives at precision >= ``precision`` (``pr_curve`` dict), and it."""
    thr = curve_threshold(curve, precision)
    recall = None if thr is None else max(r for s, r in zip(curve["score"], curve["recall"]) if s == thr)
    return {"precision": precision, "recall": recall, "threshold": thr}


def miss_gallery(ds, records: list[dict], threshold: float, path: Path, k: int = 6, tile: int = 320,
                 drawn: list | None = None) -> Path | None:
    """A grid of the ``k`` photos with the most missed fruit at ``threshold`` (box IoU 0.5), boxes drawn; the
    image ids of its tiles, in order, are appended to ``drawn``."""
    import cv2

    from ..matching import match_image

    fruit = next(c for c, n in ds.cat_names.items() if n == "fruit")
    by_img: dict[int, list] = {}
    for r in records:
        if r["score"] >= threshold:
            by_img.setdefault(r["image_id"], []).append(r)
    scored = []  # matched on the annotations (box IoU needs no pixels); only the photos drawn are decoded
    for rec in ds.images:
        gts = [{"class_name": "fruit", "bbox": a["bbox"], "segmentation": a["_rle"], "iscrowd": a.get("iscrowd", 0)}
               for a in ds.anns.get(rec["id"], []) if a["category_id"] == fruit]
        dts = _dt_items(by_img.get(rec["id"], []), ds.cat_names)
        m = match_image(gts, dts, "bbox")
        missed = [g for g, sc in zip(gts, m.gt_score) if sc is None and not g["iscrowd"]]
        scored.append((len(missed), rec["id"], rec, missed, dts, m))
    scored.sort(key=lambda t: (-t[0], t[1]))
    tiles = []
    for n_miss, _, rec, missed, dts, m in scored[:k]:
        if n_miss == 0:
            break
        s = ds.sample(rec)
        img = cv2.cvtColor(s.frame.rgb, cv2.COLOR_RGB2BGR).copy()
        for d, hit in zip(dts, m.dt_hit):
            x, y, w, h = (int(round(v)) for v in d["bbox"])
            cv2.rectangle(img, (x, y), (x + w, y + h), (0, 200, 0) if hit else (0, 220, 255), 2)
        for g in missed:
            x, y, w, h = (int(round(v)) for v in g["bbox"])
            cv2.rectangle(img, (x, y), (x + w, y + h), (0, 0, 255), 2)
        f = tile / max(img.shape[:2])
        img = cv2.resize(img, (int(img.shape[1] * f), int(img.shape[0] * f)), interpolation=cv2.INTER_AREA)
        canvas = np.full((tile, tile, 3), 255, np.uint8)
        canvas[:img.shape[0], :img.shape[1]] = img
        cv2.putText(canvas, f"{s.file_name}: {n_miss} missed", (4, tile - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(canvas)
        if drawn is not None:
            drawn.append(rec["id"])
    if not tiles:
        return None
    cols = min(3, len(tiles))
    rows = [np.hstack(tiles[i:i + cols] + [np.full((tile, tile, 3), 255, np.uint8)] * (cols - len(tiles[i:i + cols])))
            for i in range(0, len(tiles), cols)]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack(rows))
    return path


def add_real_metrics(r: CocoResult, ds, out: Path | None, resamples: int = 200, seed: int = 0,
                     gallery: int = 6) -> CocoResult:
    """Put the real-photo figures into ``r.metrics["real"]`` (and the gallery PNG into ``out``); ``ds``: the
    split the result scored (every image of it)."""
    gt = ds.coco_dict()
    cat = r.metrics["dataset"]["category_ids"]["fruit"]
    curve = r.metrics["pr_curves"]["fruit"]
    real = {"data": r.metrics["dataset"].get("arg"), "split": r.metrics["dataset"].get("split"),
            "box_ap50": ap50_interval(gt, r.predictions, cat, resamples, seed),
            "recall_at_precision": recall_at_precision(curve)}
    if out is not None and gallery:
        drawn: list = []
        g = miss_gallery(ds, r.predictions, r.operating_point["threshold"], Path(out) / GALLERY_PNG, gallery, drawn=drawn)
        real["gallery"] = None if g is None else g.name
        real["gallery_frames"] = drawn  # the image ids of its tiles (the report links each into the review page)
    r.metrics["real"] = real
    return r
