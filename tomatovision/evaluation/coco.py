"""Score a model on a dataset split: COCO box and mask metrics, precision / recall at the operating threshold,
confusion matrix, PR curves, per-ripeness AP, CPU latency; writes ``metrics.json`` and ``predictions.json``
(COCO results with the dataset's own category ids, so any COCO tool can score it)."""
from __future__ import annotations

import json
import statistics
from pathlib import Path

import numpy as np

from ..data import DatasetError
from ..engine import Evaluator, Result
from ..matching import Matches, match_image
from ..metrics.coco import coco_evaluate, not_scored, results_from_instances
from ..metrics.confusion import confusion_matrix, plot_confusion
from ..metrics.precision_recall import (confidence_curves, plot_confidence, plot_pr, pr_curve, precision_recall,
                               recall_by_attribute)

TASKS = {"segmentation": "segm", "detection": "bbox"}  # task -> IoU type of the operating point
NO_MASKS = "the dataset has boxes only (info.masks false): no mask metric; the operating point is on box IoU"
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
    """Ground-truth items for matching; a fruit with a 3D label gets its visibility bin as ``visible``; a VOC
    ``difficult`` object is a crowd region (neither hit nor miss), as in the COCO scoring."""
    vis = {f.fruit_id: visibility_bin(f.visible_fraction) for f in sample.fruits}
    return [{"class_name": i.class_name, "bbox": list(i.bbox), "segmentation": i.rle,
             "attributes": {**(i.attributes or {}), **({"visible": vis[i.fruit_id]} if i.fruit_id in vis else {})},
             "iscrowd": int(bool((i.attributes or {}).get("difficult")))} for i in sample.instances]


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


class CocoEvaluator(Evaluator):
    """COCO scoring of a model (``process(sample, fms)`` with the frame's raw predictions in ``fms.predictions``):
    box and mask AP, the operating point, confusion, PR and confidence curves, per-ripeness AP, latency.

    task: "segmentation" (operating point on mask IoU) or "detection" (box IoU); the operating score threshold
    is the runner's (``bind``; one rule: :func:`tomatovision.engine.options.operating_threshold`); only: the
    classes scored (default: every model class that is a dataset category)."""

    local_only = ("_gt",)  # the dataset's COCO dict: needed by result() only, never shipped to a worker
    needs_labels = True  # a dataset without annotations is refused first (engine.frames.require_labels)

    def __init__(self, task: str = "segmentation", only: tuple[str, ...] | None = None):
        if task not in TASKS:
            raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
        self.task, self.iou_type, self.threshold = task, TASKS[task], None
        self.only = only  # score only these classes (e.g. ("fruit",) on a fruit-only real set)
        self.classes: list[str] = []
        self._gt: dict | None = None
        super().__init__()

    def reset(self) -> None:
        self.records: list[dict] = []
        self.pairs: list = []
        self.matches = Matches()
        self.latency_s: list[float] = []
        self.image_ids: list[int] = []
        self.threads: list[int] = []
        self.image_sizes: list[tuple[int, int]] = []

    def bind(self, ds, model=None, score_threshold: float | None = None) -> None:
        """The model's classes that are the dataset's categories, their ids, the operating threshold."""
        if model is None:
            raise ValueError("COCO scoring needs a model's predictions, not the ground-truth masks")
        self.cat_ids = {name: cid for cid, name in ds.cat_names.items()}
        self.classes = [c for c in model.classes if c in self.cat_ids and (self.only is None or c in self.only)]
        if not self.classes:
            raise DatasetError(ds.annotations_path, "categories", f"none of the model's classes "
                               f"{list(model.classes)} is a category of the dataset {sorted(self.cat_ids)}")
        self.names = {self.cat_ids[c]: c for c in self.classes}
        self.has_masks = getattr(ds, "has_masks", True)
        if not self.has_masks:  # box-only ground truth: the operating point on box IoU, no mask metric
            self.iou_type = "bbox"
        self.model_name = model.name
        self.model_info = self.context.get("model") or model.describe()  # with the threshold in use
        self.device = str(getattr(model, "device", "cpu"))
        if score_threshold is None:
            from ..engine.options import operating_threshold

            score_threshold = operating_threshold(model)[0]
        self.threshold = float(score_threshold)
        self._gt = ds.coco_dict()

    def process(self, sample, fms) -> None:
        pred = fms.predictions
        if pred is None:
            raise ValueError("CocoEvaluator needs the frame's predictions (run it with a model as the mask source)")
        recs = results_from_instances(sample.image_id, pred, {c: self.cat_ids[c] for c in self.classes})
        self.records.extend(recs)
        gts = [g for g in _gt_items(sample) if g["class_name"] in self.classes]
        dts = _dt_items(recs, self.names)
        self.pairs.append((gts, dts))
        self.matches.extend(match_image(gts, dts, self.iou_type))
        self.image_ids.append(sample.image_id)
        self.latency_s.append(float(fms.latency_s))
        self.threads.append(_threads())
        self.image_sizes.append(tuple(int(x) for x in sample.frame.rgb.shape[:2]))

    def result(self) -> "CocoResult":
        classes, records, threshold, iou_type = self.classes, self.records, self.threshold, self.iou_type
        cat_ids = self.cat_ids
        eval_ids = [cat_ids[c] for c in classes]
        keep = set(self.image_ids)
        gt = dict(self._gt)
        gt["images"] = [r for r in gt["images"] if r["id"] in keep]
        gt["annotations"] = [a for a in gt["annotations"] if a["image_id"] in keep]
        ctx = self.context
        metrics: dict = {
            "model": self.model_info, "task": self.task, "classes": classes,
            "dataset": {"path": ctx.get("dataset_path"), "arg": ctx.get("dataset"), "split": ctx.get("split"),
                        "n_images": len(self.image_ids), "category_ids": {c: cat_ids[c] for c in classes}},
            "provenance": ctx.get("provenance"),
        }
        for t in ("bbox", "segm"):
            metrics[t] = (coco_evaluate(gt, records, t, cat_ids=eval_ids) if t == "bbox" or self.has_masks else
                          not_scored(NO_MASKS, classes))
        if "fruit" in classes and any((a.get("attributes") or {}).get("ripeness") for a in gt["annotations"]):
            values = sorted({a["attributes"]["ripeness"] for a in gt["annotations"]
                             if a["category_id"] == cat_ids["fruit"] and (a.get("attributes") or {}).get("ripeness")})
            metrics["fruit_by_ripeness"] = {
                v: {t: _short(coco_evaluate(_subset_gt(gt, cat_ids["fruit"], "ripeness", v), records, t,
                                            cat_ids=[cat_ids["fruit"]])) for t in ("bbox", "segm")} for v in values}
        matches = self.matches
        op = {"threshold": threshold, "iou_type": iou_type, "iou_thr": 0.5,
              "all": precision_recall(matches, threshold),
              "per_class": {c: precision_recall(matches, threshold, c) for c in classes}}
        if "fruit" in classes:
            op["fruit_recall_by_ripeness"] = recall_by_attribute(matches, threshold, "ripeness")
            op["fruit_recall_by_visibility"] = recall_by_attribute(matches, threshold, "visible")
        metrics["operating_point"] = op
        metrics["confusion"] = confusion_matrix(self.pairs, classes, iou_type, 0.5, threshold)
        curves = {c: pr_curve(matches, c) for c in classes}
        op["best_f1"] = {c: {k: v for k, v in confidence_curves(curves[c]).items() if k.startswith("best")}
                         for c in classes}
        metrics["latency_ms"] = latency_record(self.latency_s, self.device, self.threads, self.image_sizes,
                                               self.model_info)
        metrics["pr_curves"] = curves
        return CocoResult(metrics, records, self.model_name)


def _threads() -> int:
    try:
        import torch

        return int(torch.get_num_threads())
    except ImportError:  # pragma: no cover - torch is a dependency
        return 1


def latency_record(lat_s: list[float], device: str, threads: list[int], sizes: list[tuple[int, int]],
                   model_info: dict) -> dict:
    """Median / mean / p90 predict() time per image with what it depends on: device, threads, input size."""
    if not lat_s:
        return {"n": 0}
    out = {"median": round(1e3 * statistics.median(lat_s), 2), "mean": round(1e3 * float(np.mean(lat_s)), 2),
           "p90": round(1e3 * float(np.percentile(lat_s, 90)), 2), "n": len(lat_s), "device": device,
           "threads": sorted(set(threads)) if len(set(threads)) > 1 else threads[0],
           "image_hw": list(max(sizes)) if sizes else None, "input_size": model_info.get("imgsz")}
    return out


class CocoResult(Result):
    """A model's COCO scoring: ``metrics`` (metrics.json), ``predictions`` (COCO results with the dataset's own
    category ids), ``save()`` (both files and the plots), ``plot()``, ``__str__``."""

    def __init__(self, metrics: dict, predictions: list[dict], model_name: str):
        super().__init__(metrics)
        self.task = self.metrics["task"]
        self.predictions = predictions
        self.model_name = model_name

    def per_class(self, iou_type: str) -> dict[str, dict]:
        """class -> {AP, AP50, AP75, n_gt} for ``bbox`` or ``segm``."""
        return self.metrics.get(iou_type, {}).get("per_class", {})

    @property
    def operating_point(self) -> dict:
        return self.metrics.get("operating_point", {})

    @property
    def latency(self) -> dict:
        """median / mean / p90 ms per image with device, threads and input size."""
        return self.metrics.get("latency_ms", {})

    def __str__(self) -> str:
        d = self.metrics["dataset"]
        return "\n".join([f"{self.model_name} on {d.get('arg')}/{d.get('split')} ({d['n_images']} images)",
                          *summary_lines(self.metrics)])

    def plot(self, out_dir) -> list[Path]:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        m = self.metrics
        curves, op, threshold = m["pr_curves"], m["operating_point"], m["operating_point"]["threshold"]
        where = (f"{self.model_name} on {Path(str(m['dataset'].get('path'))).name}/{m['dataset'].get('split')} "
                 f"({op['iou_type']}, IoU 0.5)")
        plot_pr(curves, out / PR_PNG, where,
                marks={f"operating point (score >= {threshold:g})": (op["all"]["recall"], op["all"]["precision"])})
        plot_confidence(curves, out / CONF_PNG, where, threshold)
        plot_confusion(m["confusion"], out / CONFUSION_PNG,
                       f"{where}\nscore >= {threshold:g}; colour: share of the ground-truth row")
        return [out / PR_PNG, out / CONF_PNG, out / CONFUSION_PNG]

    def save(self, out_dir, plots: bool = True) -> dict[str, Path]:
        """predictions.json, the plots and metrics.json (which lists the files)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / PREDICTIONS).write_text(json.dumps(self.predictions))
        files = {"predictions": PREDICTIONS}
        if plots:
            self.plot(out)
            files.update({"pr_curves": PR_PNG, "confidence_curves": CONF_PNG, "confusion": CONFUSION_PNG})
        self.metrics["files"] = files
        return {**super().save(out, plots=False), **{k: out / v for k, v in files.items()}}


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def summary_lines(m: dict) -> list[str]:
    """The text summary of a model's metrics: AP per IoU type and class, per ripeness, the operating point
    with recall by ripeness and visibility, latency with what it depends on."""
    lines = []
    from ..models.predictions import summary_line

    note = summary_line(m.get("model") or {})  # a predictions file: what of it was not scored, said once
    if note:
        lines.append(note)
    for t in ("bbox", "segm"):
        if m[t].get("not_scored"):
            lines.append(f"{t}: not scored: {m[t]['not_scored']}")
            continue
        lines.append(f"{t}: AP {_fmt(m[t]['AP'])}  AP50 {_fmt(m[t]['AP50'])}  AP75 {_fmt(m[t]['AP75'])}")
        for c, v in m[t]["per_class"].items():
            lines.append(f"  {c:<10} AP {_fmt(v['AP'])}  AP50 {_fmt(v['AP50'])}  (n_gt {v['n_gt']})")
    for v, d in m.get("fruit_by_ripeness", {}).items():
        lines.append(f"fruit ({v}): box AP50 {_fmt(d['bbox']['AP50'])}  mask AP50 {_fmt(d['segm']['AP50'])}"
                     f"  (n_gt {d['bbox']['n_gt']})")
    op = m["operating_point"]
    a = op["all"]
    lines.append(f"at score >= {op['threshold']:g} ({op['iou_type']} IoU >= 0.5): precision {_fmt(a['precision'])}"
                 f"  recall {_fmt(a['recall'])}  (tp {a['tp']}, fp {a['fp']}, fn {a['fn']})")
    for key in ("fruit_recall_by_ripeness", "fruit_recall_by_visibility"):
        if op.get(key):
            lines.append(f"  fruit recall by {key.rsplit('_', 1)[1]}: "
                         + ", ".join(f"{v} {_fmt(d['recall'])} (n {d['n_gt']})" for v, d in op[key].items()))
    lat = m["latency_ms"]
    if lat.get("n"):
        lines.append(f"latency: median {lat['median']:.1f} ms/image on {lat['device']}, {lat.get('threads')} torch "
                     f"threads, image {lat.get('image_hw')} (n {lat['n']})")
    return lines


def evaluate_model(model, data, split: str | None = "test", out: str | Path | None = None,
                   task: str = "segmentation", threshold: float | None = None, progress: bool = True,
                   max_images: int | None = None, plots: bool = True, options=None) -> dict:
    """Run a model (a model object, a zoo name, or a :class:`~tomatovision.engine.options.MaskSource`) on every
    image of ``split`` of ``data`` (DIR|CARD) and score it (see module doc) at ``threshold`` (None: the model's
    own): one :class:`CocoEvaluator` driven by the frame runner with ``options`` (EngineOptions); writes its
    files to ``out``; returns the metrics."""
    from dataclasses import replace

    from ..engine.frames import run
    from ..engine.options import LOCAL, MaskSource

    source = model if isinstance(model, MaskSource) else MaskSource(model)
    if threshold is not None:
        source = replace(source, score_threshold=threshold)
    (res,) = run([CocoEvaluator(task)], data, split=split, masks=source, limit=max_images,
                 progress=progress, options=options or LOCAL)
    if out is not None:
        res.save(out, plots=plots)
    return res.metrics
