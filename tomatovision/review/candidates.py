"""Predictions as label candidates: a predictions file or a model run lazily per frame, and the annotation an
accepted (or corrected) prediction becomes, with the estimators' 3-D output under ``estimated_3d``.

A prediction is named by its ``key`` (a hash of image id, class, score and mask), stable across server restarts
for the same file or model. On a frame, a fruit prediction is ``accepted`` (an annotation carries its key),
``rejected`` (``info.review.rejected`` lists it), ``labelled`` (it overlaps a fruit annotation with mask IoU
>= 0.5: the frame already has that fruit) or a ``candidate``. See docs/review.md.
"""
from __future__ import annotations

import hashlib
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..estimators.fruit import STEM_CLASSES
from ..instances import Instance, Instances, decode_mask, encode_mask, mask_bbox, stored_rle
from ..matching import IOU_THRESHOLD, mask_iou


class BadMask(ValueError):
    """A corrected mask that is not a valid RLE of the frame's size (``field`` names the bad part)."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field


class PredictionSource:
    """A predictions file (``PredictionsFile``) or a zoo model, as per-frame Instances with every score.

    A model runs on a frame the first time the frame is asked for; its output is cached (all frames: a model
    pass is the slow part)."""

    def __init__(self, predictions_file=None, model=None, model_name: str | None = None):
        self.file, self.model = predictions_file, model
        self.kind = "file" if predictions_file is not None else "model"
        src = predictions_file if predictions_file is not None else model
        self.name = str(predictions_file.path) if predictions_file is not None else (model_name or model.name)
        self.label = Path(self.name).name if self.kind == "file" else self.name  # stored with each label
        self.classes = tuple(src.classes)
        self.score_threshold = float(src.score_threshold)
        self.predicts_stems = any(c in self.classes for c in STEM_CLASSES)
        self._cache: dict[int, Instances] = {}
        self._lock = threading.Lock()

    def has(self, image_id: int) -> bool:
        """Whether the frame's predictions are at hand without running anything."""
        return self.kind == "file" or image_id in self._cache

    def instances(self, image_id: int, rec: dict, intrinsics, sample_fn) -> Instances:
        """Every prediction of one frame (``sample_fn()`` gives the Sample, read only when a model runs)."""
        if self.kind == "file":
            return self.file.predict(SimpleNamespace(frame_id=image_id, intrinsics=intrinsics))
        with self._lock:
            if image_id not in self._cache:
                self._cache[image_id] = self.model.predict(sample_fn().frame)
            return self._cache[image_id]

    def describe(self) -> dict:
        return {"file" if self.kind == "file" else "model": self.name, "kind": self.kind, "source": self.label,
                "classes": list(self.classes), "score_threshold": self.score_threshold,
                "predicts_stems": self.predicts_stems}


def prediction_key(image_id: int, inst: Instance) -> str:
    """A short stable name of one prediction of one frame."""
    c = inst.rle["counts"]
    c = c.decode("ascii") if isinstance(c, bytes) else str(c)
    raw = f"{image_id}|{inst.class_name}|{float(inst.score or 0):.6f}|{inst.rle['size']}|{c}"
    return hashlib.sha1(raw.encode()).hexdigest()[:12]


def candidates(image_id: int, preds: Instances, gt_fruits: list[Instance], gt_ids: list[int],
               accepted: dict[str, int], rejected: set[str]) -> list[dict]:
    """The frame's fruit predictions with their status (module doc), best score first."""
    fruit = [p for p in preds if p.class_name == "fruit"]
    iou = mask_iou(fruit, gt_fruits)
    out = []
    for i, p in enumerate(fruit):
        key = prediction_key(image_id, p)
        j = int(np.argmax(iou[i])) if gt_fruits else -1
        best = float(iou[i, j]) if j >= 0 else None
        if key in accepted:
            status, ann = "accepted", accepted[key]
        elif key in rejected:
            status, ann = "rejected", None
        elif best is not None and best >= IOU_THRESHOLD:
            status, ann = "labelled", gt_ids[j]
        else:
            status, ann = "candidate", None
        out.append({"key": key, "index": i, "score": round(float(p.score if p.score is not None else 1.0), 4),
                    "bbox": [round(float(b), 1) for b in p.bbox], "area": int(p.area), "status": status,
                    "ann_id": ann, "iou": None if best is None else round(best, 3), "_inst": p})
    out.sort(key=lambda c: -c["score"])
    return out


def mask_payload(inst: Instance) -> dict:
    """The mask as an uncompressed, column-major RLE ``{size: [h, w], counts: [runs...]}`` (first run: zeros)."""
    m = decode_mask(inst.rle)
    flat = m.T.reshape(-1).astype(np.int8)
    change = np.flatnonzero(np.diff(flat)) + 1
    edges = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(edges).tolist()
    if flat.size and flat[0]:
        runs = [0] + runs
    return {"size": [int(s) for s in m.shape], "counts": runs}


def parse_mask(mask, h: int, w: int) -> np.ndarray:
    """A client's mask (``{size: [h, w], counts: [runs]}`` column-major, or a COCO RLE string) as a bool (h, w)
    array; BadMask naming the field otherwise, or when it is empty."""
    from ..instances import check_rle

    if not isinstance(mask, dict) or "size" not in mask or "counts" not in mask:
        raise BadMask("mask", "must be an RLE {size: [h, w], counts: [...] or '...'}")
    if mask["size"] != [h, w]:
        raise BadMask("mask.size", f"{mask['size']!r} is not the frame's [{h}, {w}]")
    c = mask["counts"]
    if isinstance(c, list):
        if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in c) or sum(c) != h * w:
            raise BadMask("mask.counts", f"run lengths must be integers >= 0 summing to {h * w} (h x w)")
        flat = np.repeat(np.arange(len(c)) % 2, c).astype(bool)
        m = flat.reshape(w, h).T
    elif isinstance(c, str):
        try:
            check_rle({"size": [h, w], "counts": c}, h, w)
            m = decode_mask({"size": [h, w], "counts": c})
        except (ValueError, TypeError) as e:
            raise BadMask("mask.counts", f"malformed RLE string: {e}") from None
    else:
        raise BadMask("mask.counts", "must be a list of run lengths or an RLE string")
    if not m.any():
        raise BadMask("mask", "is empty: paint the fruit, or reject the prediction")
    return np.ascontiguousarray(m)


def union(instances, shape) -> np.ndarray:
    out = np.zeros(shape, bool)
    for inst in instances:
        out |= decode_mask(inst.rle)
    return out


def fruit_annotation(sample, mask: np.ndarray, pred: Instance, key: str, source: PredictionSource,
                     preds: Instances, other_fruits: list[Instance], category_id: int, corrected: bool,
                     labeller: str, time: str, settings: dict | None = None) -> dict:
    """The annotation an accepted prediction becomes (without its id): mask RLE, box, area, where it came from,
    and the estimators' centre / pose / approach under ``estimated_3d`` (never ``fruit_3d``, the geometry label
    the estimators are scored against)."""
    from ..estimators.fruit import dataset_settings, estimate_fruit, frame_has_depth, place_fruits, stem_observation

    frame = sample.frame
    shape = mask.shape
    thr = source.score_threshold
    kept = [p for p in preds if (p.score if p.score is not None else 1.0) >= thr]
    stem_mask = union([p for p in kept if p.class_name in STEM_CLASSES], shape)
    ped = [p for p in kept if p.class_name == "peduncle"]
    fruit_masks = [mask, *(decode_mask(p.rle) for p in other_fruits)]
    others = np.logical_or.reduce(fruit_masks[1:], initial=False) & ~mask if other_fruits else np.zeros(shape, bool)
    ped_mask = union(ped, shape) if ped else None
    placed = (place_fruits(frame, fruit_masks) if frame_has_depth(frame)  # once: the continuation and the sweep
              else [None] * len(fruit_masks))
    settings = settings or dataset_settings(None)
    stems = stem_observation(frame, stem_mask, settings["noise_scale"], peduncle_mask=ped_mask,
                             fruit_masks=fruit_masks, placed=placed)
    est = estimate_fruit(frame, mask, stems=stems, peduncle_mask=ped_mask,
                         other_fruits_mask=others if others.any() else None, with_stems=source.predicts_stems,
                         placed=placed[0], **settings)
    return {"image_id": int(frame.frame_id),
            "category_id": int(category_id), "segmentation": stored_rle(encode_mask(mask)),
            "bbox": [round(float(b), 2) for b in mask_bbox(mask)], "area": int(mask.sum()), "iscrowd": 0,
            "label_source": "prediction-corrected" if corrected else "prediction",
            "prediction": {"score": None if pred.score is None else round(float(pred.score), 6),
                           "source": source.label,
                           "key": key, "class": pred.class_name},
            "labeller": labeller, "time": time, "estimated_3d": est}


__all__ = ["BadMask", "PredictionSource", "candidates", "fruit_annotation", "mask_payload", "parse_mask",
           "prediction_key"]
