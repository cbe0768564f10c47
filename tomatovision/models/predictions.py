"""A COCO results file replayed as a model: score another tool's predictions (detectron2, mmdetection,
ultralytics ``save_json``) exactly as a zoo model's.

The file is a list of ``{image_id, category_id, score, segmentation?, bbox?}`` (or a dict with that list under
``annotations`` and optional ``categories`` with names). ``segmentation`` is an RLE (``{size, counts}``,
compressed string or uncompressed list) or polygons; a record with only a ``bbox`` is a box detection (its mask
is the box, as a box detector's). Category ids map to our classes through ``classes`` ({file id or file
category name: our class}; default: the dataset's own category ids, which is what our ``predictions.json``
uses). Records of unmapped categories are left out and counted (``describe()["skipped"]``).
"""
from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

from ..data.errors import DatasetError
from ..data.importers import segmentation_to_rle
from ..instances import CLASSES, Instance, Instances, coco_rle, stored_rle
from .base import Model

DEFAULT_THRESHOLD = 0.5


def parse_classes(spec: str | None) -> dict[str, str] | None:
    """``"1=fruit,2=peduncle,tomato=fruit,3=-"`` -> {"1": "fruit", ...}; ``-`` drops a category."""
    if not spec:
        return None
    out = {}
    for part in spec.split(","):
        if "=" not in part:
            raise ValueError(f"--classes entry {part!r} is not FILE_CATEGORY=CLASS (e.g. 1=fruit or tomato=fruit)")
        k, v = (t.strip() for t in part.split("=", 1))
        if not k or (v != "-" and v not in CLASSES):
            raise ValueError(f"--classes entry {part!r}: the class must be one of {list(CLASSES)} or '-'")
        if k in out:
            raise ValueError(f"--classes maps {k!r} twice ({k}={out[k]} and {k}={v}): give each file category once")
        out[k] = v
    return out


class PredictionsFile(Model):
    """Instances of a COCO results file, returned by ``predict(frame)`` for ``frame.frame_id`` (the image id)."""

    name = "predictions"

    def __init__(self, path: str | Path, dataset_categories: dict[int, str], classes: dict[str, str] | None = None,
                 score_threshold: float | None = None):
        self.path = Path(path)
        self.weights_path = str(self.path)
        recs, names = self._read()
        mapping = self._mapping(dataset_categories, names, classes)
        self.by_image: dict[int, list[tuple[int, dict]]] = defaultdict(list)
        skipped: Counter = Counter()
        for i, r in enumerate(recs):
            self._check(i, r)
            cls = mapping.get(int(r["category_id"]))
            if cls is None:
                skipped[int(r["category_id"])] += 1
                continue
            self.by_image[int(r["image_id"])].append((i, {**r, "_class": cls}))
        if not recs:
            raise DatasetError(self.path, "<json>", "holds no prediction (an empty list): nothing to score")
        if not any(self.by_image.values()):
            raise DatasetError(self.path, "category_id", f"no prediction maps to a class: the file's categories "
                               f"{sorted(skipped)} are not mapped ({self._map_text(mapping)}); use --classes")
        self.skipped = {str(k): v for k, v in sorted(skipped.items())}
        present = {r["_class"] for v in self.by_image.values() for _, r in v}
        self.classes = tuple(c for c in CLASSES if c in present)  # the classes the file predicts (scored ones)
        self.device = "none (a predictions file)"
        self.mapping = mapping
        self.score_threshold = DEFAULT_THRESHOLD if score_threshold is None else float(score_threshold)
        self.threshold_source = ("given" if score_threshold is not None else
                                 f"default {DEFAULT_THRESHOLD} (a predictions file has no operating threshold)")
        self.n_records = len(recs)

    # --- reading -------------------------------------------------------------------------------------------
    def _read(self) -> tuple[list, dict[int, str]]:
        try:
            doc = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DatasetError(self.path, "<file>", "predictions file not found") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise DatasetError(self.path, "<json>", f"not a JSON file: {e}") from None
        names: dict[int, str] = {}
        if isinstance(doc, dict):
            for j, c in enumerate(doc.get("categories") or []):
                if not (isinstance(c, dict) and isinstance(c.get("id"), int) and isinstance(c.get("name"), str)):
                    raise DatasetError(self.path, f"categories[{j}]", "needs an integer id and a string name")
                names[c["id"]] = c["name"]
            doc = doc.get("annotations")
        if not isinstance(doc, list):
            raise DatasetError(self.path, "<json>", "a COCO results file is a list of {image_id, category_id, "
                               "score, segmentation|bbox} (or a dict with them under 'annotations')")
        return doc, names

    def _mapping(self, dataset_categories: dict[int, str], names: dict[int, str],
                 classes: dict[str, str] | None) -> dict[int, str]:
        if classes is None:
            return {int(k): v for k, v in dataset_categories.items() if v in CLASSES}
        by_name = {v: k for k, v in names.items()}
        out = {}
        for k, v in classes.items():
            if k.lstrip("-").isdigit():
                cid = int(k)
            elif k in by_name:
                cid = by_name[k]
            else:
                raise DatasetError(self.path, "categories", f"--classes names {k!r}, which is neither a category id "
                                   f"nor a category name of the file {sorted(by_name)}")
            if v != "-":
                out[cid] = v
        return out

    @staticmethod
    def _map_text(mapping: dict[int, str]) -> str:
        return ", ".join(f"{k}={v}" for k, v in sorted(mapping.items())) or "nothing mapped"

    def _check(self, i: int, r) -> None:
        where = f"[{i}]"
        if not isinstance(r, dict):
            raise DatasetError(self.path, where, "each prediction must be an object")
        for key in ("image_id", "category_id"):
            if not isinstance(r.get(key), int) or isinstance(r.get(key), bool):
                raise DatasetError(self.path, f"{where}.{key}", f"must be an integer, got {r.get(key)!r}")
        s = r.get("score")
        if not isinstance(s, (int, float)) or isinstance(s, bool) or not math.isfinite(s) or not 0 <= s <= 1:
            raise DatasetError(self.path, f"{where}.score", f"must be a number in [0, 1], got {s!r}")
        seg, box = r.get("segmentation"), r.get("bbox")
        if seg is None and box is None:
            raise DatasetError(self.path, where, "needs a segmentation (RLE or polygons) or a bbox")
        if box is not None and not (isinstance(box, list) and len(box) == 4
                                    and all(isinstance(b, (int, float)) and math.isfinite(b) for b in box)
                                    and box[2] >= 0 and box[3] >= 0):
            raise DatasetError(self.path, f"{where}.bbox", f"must be [x, y, w, h] with w, h >= 0, got {box!r}")
        if seg is not None and not (isinstance(seg, dict) and "size" in seg and "counts" in seg) \
                and not (isinstance(seg, list) and seg and all(isinstance(p, list) and len(p) >= 6 for p in seg)):
            raise DatasetError(self.path, f"{where}.segmentation", "must be an RLE {size, counts} or a list of "
                               "polygons [x1, y1, x2, y2, ...] (3 points or more)")

    def check_against(self, ds, all_images: list[dict] | None = None) -> None:
        """Bind the file to the split ``ds`` scored (``all_images``: every image record of the dataset): at
        least one prediction must name one of its images (else an error that says what the ids look like);
        predictions of other splits' images and of ids the dataset does not have are counted
        (``foreign_images``, ``unknown_images``); a box past its image by more than 1 px is an error naming
        the record and the image size (predictions made at another resolution, or normalised)."""
        split_ids = {int(r["id"]): r for r in ds.images}
        every = {int(r["id"]) for r in (all_images or ds.images)} | set(split_ids)
        mine = self.image_ids()
        if not mine & set(split_ids):
            hint = ""
            if mine and min(mine) == 0 and {i + 1 for i in mine} & set(split_ids):
                hint = "; the file's ids start at 0 (0-based?) while the dataset's start at 1"
            raise DatasetError(self.path, "image_id", f"no prediction names an image of this dataset/split "
                               f"(the file's ids: {sorted(mine)[:5]}...; the split's: {min(split_ids)}..."
                               f"{max(split_ids)}){hint}")
        self.foreign_images = len(mine - set(split_ids))
        self.unknown_images = sorted(mine - every)
        for img_id in sorted(mine & set(split_ids)):
            rec = split_ids[img_id]
            w, h = rec["width"], rec["height"]
            for i, r in self.by_image[img_id]:
                b = r.get("bbox")
                if b is not None and (b[0] < -1 or b[1] < -1 or b[0] + b[2] > w + 1 or b[1] + b[3] > h + 1):
                    raise DatasetError(self.path, f"[{i}].bbox", f"{b} lies outside image {img_id}'s {w}x{h} "
                                       f"pixels (predictions made at another image size, or normalised?)")

    # --- the model interface -------------------------------------------------------------------------------
    def image_ids(self) -> set[int]:
        return {k for k, v in self.by_image.items() if v}

    def predict(self, frame) -> Instances:
        h, w = frame.intrinsics.height, frame.intrinsics.width
        out = Instances(image_size=(h, w))
        for i, r in self.by_image.get(int(frame.frame_id), []):
            out.append(self._instance(i, r, h, w))
        return out

    def _instance(self, i: int, r: dict, h: int, w: int) -> Instance:
        seg = r.get("segmentation")
        attrs = {}
        if seg is None:  # a box detection: its mask is the box, rasterised as faster-rcnn's own (frPyObjects)
            rle = mask_utils.frPyObjects(np.asarray([r["bbox"]], np.float64), h, w)[0]
            attrs["mask_from"] = "box"
        else:  # RLE (string or list counts) or polygons, checked as the importers check them
            rle = segmentation_to_rle(seg, h, w, self.path, f"[{i}].segmentation")
        rle = stored_rle(rle)
        bbox = tuple(float(b) for b in (r["bbox"] if r.get("bbox") is not None else mask_utils.toBbox(coco_rle(rle))))
        return Instance(r["_class"], rle, bbox, float(r["score"]), attributes=attrs)

    def describe(self) -> dict:
        return {**super().describe(), "name": f"predictions:{self.path.name}", "file": str(self.path),
                "records": self.n_records, "category_map": {str(k): v for k, v in sorted(self.mapping.items())},
                "skipped_by_category": self.skipped,
                "images_not_in_split": getattr(self, "foreign_images", None),  # predictions of other images
                "unknown_image_ids": getattr(self, "unknown_images", None)}  # ids the dataset does not have
