"""``tomatovision predict``: run a model and the estimators on every frame of a dataset, labelled or not.

:class:`Predictor` is an engine evaluator (one pass per frame, the same runner as ``evaluate``: local processes or
Ray): for each predicted fruit above the score threshold it records the box, mask and score and, where the frame
has depth, the 3-D centre, pose and approach direction (:func:`tomatovision.estimators.fruit.estimate_fruit`),
each with its refusal reason. :func:`write_outputs` writes the per-fruit table (``fruits.csv`` /
``fruits.json``), a COCO results file of every prediction (``predictions.json``: ``review --predictions``,
``evaluate detection --predictions``), overlay images and ``summary.json``.
"""
from __future__ import annotations

import csv
import io
import json
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from .data.draw import CLASS_COLOURS
from .engine.base import Evaluator, Result
from .estimators.fruit import (STEM_CLASSES, dataset_settings, estimate_fruit, frame_has_depth, place_fruits,
                               stem_observation)
from .instances import coco_rle

CSV_FIELDS = ("image_id", "file_name", "instance", "score", "bbox_x", "bbox_y", "bbox_w", "bbox_h", "area_px",
              "center_x_m", "center_y_m", "center_z_m", "radius_m", "phi_deg", "theta_deg", "approach",
              "position_reason", "pose_reason", "approach_reason", "mask_rle")
RGB_ONLY = ("RGB only (no depth images): fruits are detected but their 3-D centre, pose and approach need depth "
            "and are not estimated")


def _overlay(rgb: np.ndarray, fruits: list[dict], others: list, max_side: int = 960) -> bytes:
    """JPEG bytes: predicted masks (class colours), fruit boxes with index, score and approach."""
    img = rgb.astype(np.float32)
    for inst in others:
        m = inst.mask
        img[m] = 0.55 * img[m] + 0.45 * np.array(CLASS_COLOURS[inst.class_name], np.float32)
    for f in fruits:
        m = f["_mask"]
        img[m] = 0.55 * img[m] + 0.45 * np.array(CLASS_COLOURS["fruit"], np.float32)
    img = np.ascontiguousarray(np.clip(img, 0, 255).astype(np.uint8))
    scale = max(1, round(min(img.shape[:2]) / 240))
    for f in fruits:
        x, y, w, h = (int(round(v)) for v in f["bbox"])
        cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), (255, 255, 255), scale)
        text = f"{f['instance']} {f['score']:.2f}" + (f" {f['approach'][0].upper()}" if f.get("approach") else "")
        cv2.putText(img, text, (x, max(y - 3, 9 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.3 * scale,
                    (255, 255, 255), max(1, scale // 2), cv2.LINE_AA)
    s = min(1.0, max_side / max(img.shape[:2]))
    if s < 1:
        img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
    return buf.tobytes()


class PredictResult(Result):
    """The per-fruit rows, the COCO results and counts of one predict run."""

    task = "fruits"

    def __init__(self, metrics: dict, fruits: list[dict], coco: list[dict], overlays: list[tuple[str, bytes]]):
        super().__init__(metrics)
        self.fruits, self.coco, self.overlays = fruits, coco, overlays

    def plot(self, out_dir) -> list[Path]:
        return []

    def __str__(self) -> str:
        m = self.metrics
        lines = [f"{m['frames']} frames, {m['fruits']} fruits at score >= {m['score_threshold']:g} "
                 f"({m['model']} on {m['dataset']}, split {m['split']})"]
        if m.get("rgb_only"):
            lines.append(RGB_ONLY)
        else:
            for k in ("position", "pose", "approach"):
                n = m["estimated"][k]
                lines.append(f"  {k}: estimated for {n} of {m['fruits']}"
                             + ("; refused: " + "; ".join(f"{c}x {r}" for r, c in m["refusals"][k].items())
                                if m["refusals"][k] else ""))
            if m["approach_counts"]:
                lines.append("  approach: " + ", ".join(f"{k} {v}" for k, v in sorted(m["approach_counts"].items())))
        return "\n".join(lines)


class Predictor(Evaluator):
    """Collect a model's fruits with their estimates, frame by frame (``process(sample, fms)``)."""

    task = "fruits"

    def __init__(self, overlays: bool = True):
        self.overlays_on = bool(overlays)
        super().__init__()

    def reset(self) -> None:
        self.fruits: list[dict] = []
        self.coco: list[dict] = []
        self.overlays: list[tuple[str, bytes]] = []
        self.frames = 0
        self.counters_by: Counter = Counter()

    counters = ("frames",)

    def bind(self, ds, model=None, score_threshold: float | None = None) -> None:
        if model is None:
            raise ValueError("predict needs a model (--model NAME) or a predictions file")
        self.threshold = float(score_threshold if score_threshold is not None else 0.5)
        self.cat_ids = {v: k for k, v in ds.cat_names.items()}
        settings = dataset_settings(ds.doc.get("info"))
        self.protocol, self.noise_scale = settings["protocol"], settings["noise_scale"]
        self.model_classes = tuple(getattr(model, "classes", ()) or ())
        self.context["has_depth"] = ds.has_depth
        self.context.setdefault("source", getattr(model, "name", None) or type(model).__name__)

    def process(self, sample, fms) -> None:
        pred = fms.predictions
        rec_id, file_name = sample.image_id, sample.file_name or str(sample.image_id)
        self.frames += 1
        for inst in pred:
            cid = self.cat_ids.get(inst.class_name)
            if cid is None:
                self.counters_by[f"class not in the dataset: {inst.class_name}"] += 1
                continue
            self.coco.append({"image_id": rec_id, "category_id": cid, "bbox": [round(float(v), 2) for v in inst.bbox],
                              "score": round(float(inst.score if inst.score is not None else 1.0), 5),
                              "segmentation": _json_rle(inst.rle)})
        kept = [i for i in pred if i.class_name == "fruit" and (i.score is None or i.score >= self.threshold)]
        kept.sort(key=lambda i: -(i.score if i.score is not None else 1.0))
        stems_pred = [i for i in pred if i.class_name in STEM_CLASSES and (i.score is None or i.score >= self.threshold)]
        model_stems = bool(set(self.model_classes) & set(STEM_CLASSES)) or bool(stems_pred)
        frame = sample.frame
        depth = frame_has_depth(frame)
        masks = [i.mask for i in kept]
        stems = ped = None
        placed = place_fruits(frame, masks) if depth and model_stems else [None] * len(masks)  # once a frame
        if depth and stems_pred:
            stem_mask = np.zeros(frame.depth.shape, bool)
            ped = np.zeros(frame.depth.shape, bool)
            for i in stems_pred:
                m = i.mask
                stem_mask |= m
                if i.class_name == "peduncle":
                    ped |= m
            stems = stem_observation(frame, stem_mask, self.noise_scale, peduncle_mask=ped, fruit_masks=masks,
                                     placed=placed)
        union = np.zeros(frame.depth.shape, bool)
        for m in masks:
            union |= m
        rows = []
        for k, (inst, m) in enumerate(zip(kept, masks)):
            est = estimate_fruit(frame, m, stems=stems, peduncle_mask=ped, other_fruits_mask=union & ~m,
                                 protocol=self.protocol, noise_scale=self.noise_scale, with_stems=model_stems,
                                 placed=placed[k])
            rows.append({"image_id": rec_id, "file_name": file_name, "instance": k,
                         "score": round(float(inst.score if inst.score is not None else 1.0), 5),
                         "bbox": [round(float(v), 2) for v in inst.bbox], "area_px": int(m.sum()),
                         "mask_rle": _json_rle(inst.rle), **est, "_mask": m})
        if self.overlays_on:
            self.overlays.append((file_name, _overlay(frame.rgb, rows, stems_pred)))
        for r in rows:
            r.pop("_mask")
        self.fruits.extend(rows)

    def result(self) -> PredictResult:
        ctx = self.context
        est = {k: sum(1 for f in self.fruits if f["reasons"][k] is None) for k in ("position", "pose", "approach")}
        refusals = {k: dict(Counter(f["reasons"][k] for f in self.fruits if f["reasons"][k]).most_common())
                    for k in ("position", "pose", "approach")}
        rgb_only = not ctx.get("has_depth", True)
        metrics = {"dataset": ctx.get("dataset"), "dataset_path": ctx.get("dataset_path"), "split": ctx.get("split"),
                   "model": ctx.get("source"), "model_info": ctx.get("model"),
                   "score_threshold": ctx.get("score_threshold"),
                   "frames": self.frames, "fruits": len(self.fruits), "predictions": len(self.coco),
                   "rgb_only": rgb_only, "rgb_only_note": RGB_ONLY if rgb_only else None,
                   "estimated": est, "refusals": refusals,
                   "approach_counts": dict(Counter(f["approach"] for f in self.fruits if f["approach"])),
                   "skipped": dict(self.counters_by), "provenance": ctx.get("provenance")}
        return PredictResult(metrics, self.fruits, self.coco, self.overlays)


def _json_rle(rle: dict) -> dict:
    r = coco_rle(rle)
    counts = r["counts"]
    return {"size": [int(s) for s in r["size"]], "counts": counts.decode() if isinstance(counts, bytes) else counts}


def csv_row(f: dict) -> dict:
    c = f["center_m"] or [None, None, None]
    x, y, w, h = f["bbox"]
    return {"image_id": f["image_id"], "file_name": f["file_name"], "instance": f["instance"], "score": f["score"],
            "bbox_x": x, "bbox_y": y, "bbox_w": w, "bbox_h": h, "area_px": f["area_px"],
            "center_x_m": c[0], "center_y_m": c[1], "center_z_m": c[2], "radius_m": f["radius_m"],
            "phi_deg": f["phi_deg"], "theta_deg": f["theta_deg"], "approach": f["approach"],
            "position_reason": f["reasons"]["position"], "pose_reason": f["reasons"]["pose"],
            "approach_reason": f["reasons"]["approach"], "mask_rle": f["mask_rle"]["counts"]}


def write_outputs(res: PredictResult, out: Path) -> dict[str, Path]:
    """fruits.csv, fruits.json, predictions.json, overlays/*.jpg, summary.json, report.txt under ``out``."""
    out = Path(out)
    paths = {"fruits_csv": out / "fruits.csv", "fruits_json": out / "fruits.json",
             "predictions": out / "predictions.json", "summary": out / "summary.json", "report": out / "report.txt"}
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    w.writeheader()
    for f in res.fruits:
        w.writerow({k: ("" if v is None else v) for k, v in csv_row(f).items()})
    paths["fruits_csv"].write_text(buf.getvalue())
    paths["fruits_json"].write_text(json.dumps(res.fruits, indent=1, allow_nan=False) + "\n")
    paths["predictions"].write_text(json.dumps(res.coco, allow_nan=False) + "\n")
    if res.overlays:
        od = out / "overlays"
        od.mkdir()
        used: set[str] = set()
        for name, data in res.overlays:
            stem = Path(str(name)).with_suffix("").as_posix().replace("/", "__")
            base, k = stem, 1
            while stem in used:
                k += 1
                stem = f"{base}-{k}"
            used.add(stem)
            (od / f"{stem}.jpg").write_bytes(data)
        paths["overlays"] = od
    paths["summary"].write_text(json.dumps({**res.metrics, "timing": res.timing}, indent=2, allow_nan=False) + "\n")
    paths["report"].write_text(str(res) + "\n")
    return paths
