"""Score a model on a dataset split: COCO box and mask metrics, precision / recall at the operating threshold,
confusion matrix, PR curves, per-ripeness AP, CPU latency; writes ``metrics.json`` and ``predictions.json``
(COCO results with the dataset's own category ids, so any COCO tool can score it)."""
from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from ..data import DatasetError, load
from ..data.cards import resolve
from ..data.provenance import provenance
from .coco import coco_evaluate, results_from_instances
from .confusion import confusion_matrix, plot_confusion
from .matching import Matches, match_image
from .precision_recall import (confidence_curves, plot_confidence, plot_pr, pr_curve, precision_recall,
                               recall_by_attribute)

TASKS = {"segmentation": "segm", "detection": "bbox"}  # task -> IoU type of the operating point
METRICS = "metrics.json"
PREDICTIONS = "predictions.json"
PR_PNG = "pr_curves.png"
CONF_PNG = "confidence_curves.png"  # P / R / F1 against the score threshold
CONFUSION_PNG = "confusion.png"


VISIBILITY_BINS = (0.25, 0.5, 0.75)


def visibility_bin(fraction: float) -> str:
    """The bin label of a fruit's visible fraction (``FruitLabel.visible_fraction``): 0-0.25 ... 0.75-1."""
    edges = (0.0, *VISIBILITY_BINS, 1.0)
    k = sum(fraction >= e for e in VISIBILITY_BINS)
    return f"{edges[k]:.2f}-{edges[k + 1]:.2f}"


def _gt_items(sample) -> list[dict]:
    """Ground-truth items for matching; a fruit with a 3D label gets its visibility bin as ``visible``."""
    vis = {f.fruit_id: visibility_bin(f.visible_fraction) for f in sample.fruits}
    return [{"class_name": i.class_name, "bbox": list(i.bbox), "segmentation": i.rle,
             "attributes": {**(i.attributes or {}), **({"visible": vis[i.fruit_id]} if i.fruit_id in vis else {})},
             "iscrowd": 0} for i in sample.instances]


def _dt_items(records: list[dict], names: dict[int, str]) -> list[dict]:
    return [{"class_name": names[r["category_id"]], "bbox": r["bbox"], "segmentation": r["segmentation"],
             "score": r["score"]} for r in records]


def _subset_gt(gt: dict, fruit_id: int, key: str, value: str) -> dict:
    """Ground truth where fruit without ``attributes[key] == value`` become ignore regions (iscrowd=1)."""
    anns = []
    for a in gt["annotations"]:
        if a["category_id"] == fruit_id and (a.get("attributes") or {}).get(key) != value:
            a = {**a, "iscrowd": 1}
        anns.append(a)
    return {**gt, "annotations": anns}


def _short(m: dict) -> dict:
    return {k: m[k] for k in ("AP", "AP50", "AP75")} | {"n_gt": m["n_gt"]}


def evaluate_model(model, data, split: str | None = "test", out: str | Path | None = None,
                   task: str = "segmentation", threshold: float | None = None, progress: bool = True,
                   max_images: int | None = None, plots: bool = True) -> dict:
    """Run ``model.predict`` on every image of ``split`` of ``data`` (DIR|CARD) and score it (see module doc)."""
    from tqdm import tqdm

    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    path = resolve(data)
    ds = load(path)
    if split not in (None, "all") and not any("split" in r for r in ds.images):
        raise DatasetError(ds.annotations_path, "images[].split", f"the dataset has no splits; use --split all "
                                                                   f"instead of {split!r}")
    ds = ds.split(split)
    cat_ids = {name: cid for cid, name in ds.cat_names.items()}
    classes = [c for c in model.classes if c in cat_ids]
    if not classes:
        raise DatasetError(ds.annotations_path, "categories", f"none of the model's classes {list(model.classes)} "
                                                              f"is a category of the dataset {sorted(cat_ids)}")
    names = {cat_ids[c]: c for c in classes}
    eval_ids = [cat_ids[c] for c in classes]
    threshold = float(model.score_threshold if threshold is None else threshold)
    iou_type = TASKS[task]
    records, pairs, lat = [], [], []
    matches = Matches()
    images = ds.images[:max_images] if max_images else ds.images
    for k, rec in enumerate(tqdm(images, desc=f"{model.name} on {split}", disable=not progress, file=sys.stderr)):
        s = ds.sample(rec)
        if k == 0:
            model.predict(s.frame)  # warm-up, not timed
        t0 = time.perf_counter()
        pred = model.predict(s.frame)
        lat.append(time.perf_counter() - t0)
        recs = results_from_instances(s.image_id, pred, {c: cat_ids[c] for c in classes})
        records.extend(recs)
        gts = [g for g in _gt_items(s) if g["class_name"] in classes]
        dts = _dt_items(recs, names)
        pairs.append((gts, dts))
        matches.extend(match_image(gts, dts, iou_type))
    gt = ds.coco_dict()
    gt["images"] = [r for r in gt["images"] if r["id"] in {i["id"] for i in images}]
    gt["annotations"] = [a for a in gt["annotations"] if a["image_id"] in {i["id"] for i in images}]
    metrics: dict = {
        "model": model.describe(), "task": task, "classes": classes,
        "dataset": {"path": str(path), "arg": str(data), "split": split, "n_images": len(images),
                    "category_ids": {c: cat_ids[c] for c in classes}},
        "provenance": provenance(path, str(data)),
    }
    for t in ("bbox", "segm"):
        metrics[t] = coco_evaluate(gt, records, t, cat_ids=eval_ids)
    if "fruit" in classes and any((a.get("attributes") or {}).get("ripeness") for a in gt["annotations"]):
        values = sorted({a["attributes"]["ripeness"] for a in gt["annotations"]
                         if a["category_id"] == cat_ids["fruit"] and (a.get("attributes") or {}).get("ripeness")})
        metrics["fruit_by_ripeness"] = {
            v: {t: _short(coco_evaluate(_subset_gt(gt, cat_ids["fruit"], "ripeness", v), records, t,
                                        cat_ids=[cat_ids["fruit"]])) for t in ("bbox", "segm")} for v in values}
    op = {"threshold": threshold, "iou_type": iou_type, "iou_thr": 0.5,
          "all": precision_recall(matches, threshold),
          "per_class": {c: precision_recall(matches, threshold, c) for c in classes}}
    if "fruit" in classes:
        op["fruit_recall_by_ripeness"] = recall_by_attribute(matches, threshold, "ripeness")
        op["fruit_recall_by_visibility"] = recall_by_attribute(matches, threshold, "visible")
    metrics["operating_point"] = op
    metrics["confusion"] = confusion_matrix(pairs, classes, iou_type, 0.5, threshold)
    curves = {c: pr_curve(matches, c) for c in classes}
    op["best_f1"] = {c: {k: v for k, v in confidence_curves(curves[c]).items() if k.startswith("best")}
                     for c in classes}
    metrics["latency_ms"] = {"median": round(1e3 * statistics.median(lat), 2), "mean": round(1e3 * float(np.mean(lat)), 2),
                             "p90": round(1e3 * float(np.percentile(lat, 90)), 2), "n": len(lat),
                             "device": str(getattr(model, "device", "cpu"))}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / PREDICTIONS).write_text(json.dumps(records))
        metrics["files"] = {"predictions": PREDICTIONS}
        if plots:
            where = f"{model.name} on {Path(str(path)).name}/{split} ({iou_type}, IoU 0.5)"
            plot_pr(curves, out / PR_PNG, where,
                    marks={f"operating point (score >= {threshold:g})": (op["all"]["recall"], op["all"]["precision"])})
            plot_confidence(curves, out / CONF_PNG, where, threshold)
            plot_confusion(metrics["confusion"], out / CONFUSION_PNG,
                           f"{where}\nscore >= {threshold:g}; colour: share of the ground-truth row")
            metrics["files"].update({"pr_curves": PR_PNG, "confidence_curves": CONF_PNG, "confusion": CONFUSION_PNG})
        metrics["pr_curves"] = curves
        (out / METRICS).write_text(json.dumps(metrics, indent=1))
    else:
        metrics["pr_curves"] = curves
    return metrics
