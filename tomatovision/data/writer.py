"""Write a dataset folder: rgb/*.png, depth/*.png (uint16), annotations.json (COCO + tomatovision fields)."""
from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np

from ..frame import RGBDFrame
from ..instances import Instances
from ..labels import FruitLabel
from .schema import ANNOTATIONS, CATEGORIES, CATEGORY_ID, DEPTH_DIR, FORMAT_VERSION, RGB_DIR


def depth_to_png_units(depth_m: np.ndarray, depth_scale: float) -> np.ndarray:
    """Metres (0 = invalid) to uint16 units of ``depth_scale`` metres; out-of-range readings become 0."""
    d = np.rint(np.asarray(depth_m, dtype=np.float64) / depth_scale)
    d[(d < 0) | (d > 65535) | ~np.isfinite(d)] = 0
    return d.astype(np.uint16)


class DatasetWriter:
    """Accumulates images and writes ``annotations.json`` on ``close()``; refuses to overwrite a dataset."""

    def __init__(self, root: str | Path, info: dict | None = None, overwrite: bool = False):
        self.root = Path(root)
        if (self.root / ANNOTATIONS).exists() and not overwrite:
            raise FileExistsError(f"{self.root / ANNOTATIONS} exists; refusing to overwrite a dataset")
        (self.root / RGB_DIR).mkdir(parents=True, exist_ok=True)
        (self.root / DEPTH_DIR).mkdir(parents=True, exist_ok=True)
        self.info = dict(info or {})
        self.images: list[dict] = []
        self.annotations: list[dict] = []

    def add(self, frame: RGBDFrame, instances: Instances, fruits: list[FruitLabel], split: str | None = None,
            image_id: int | None = None, extra: dict | None = None) -> int:
        """Write one frame's PNGs and queue its records; returns the image id."""
        image_id = len(self.images) + 1 if image_id is None else image_id
        k = self.record_image(frame, image_id, split, extra)
        labels = {f.fruit_id: f for f in fruits}
        for inst in instances:
            self.record_instance(inst, image_id, labels.get(inst.fruit_id) if inst.class_name == "fruit" else None)
        self.write_pngs(frame, self.images[k])
        return image_id

    def record_image(self, frame: RGBDFrame, image_id: int, split: str | None, extra: dict | None) -> int:
        intr = frame.intrinsics
        rec = {"id": image_id, "file_name": f"{RGB_DIR}/{image_id:06d}.png", "width": intr.width,
               "height": intr.height, "depth_file": f"{DEPTH_DIR}/{image_id:06d}.png",
               "intrinsics": intr.to_dict()}
        if split is not None:
            rec["split"] = split
        rec.update(extra or {})
        self.images.append(rec)
        return len(self.images) - 1

    def record_instance(self, inst, image_id: int, label: FruitLabel | None) -> None:
        ann = {"id": len(self.annotations) + 1, "image_id": image_id, "category_id": CATEGORY_ID[inst.class_name],
               "segmentation": inst.rle, "bbox": [round(float(b), 2) for b in inst.bbox],
               "area": inst.area, "iscrowd": 0}
        if inst.fruit_id is not None:
            ann["fruit_id"] = int(inst.fruit_id)
        if inst.score is not None:
            ann["score"] = float(inst.score)
        if label is not None:
            ann["fruit_3d"] = _rounded(label.to_dict())
        if inst.attributes:
            ann["attributes"] = inst.attributes
        self.annotations.append(ann)

    def write_pngs(self, frame: RGBDFrame, rec: dict) -> None:
        cv2.imwrite(str(self.root / rec["file_name"]), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(self.root / rec["depth_file"]), depth_to_png_units(frame.depth, frame.intrinsics.depth_scale))

    def close(self) -> Path:
        """Write annotations.json atomically and return its path."""
        doc = {"info": {"format": "tomatovision", "format_version": FORMAT_VERSION, **self.info},
               "licenses": [], "images": self.images, "annotations": self.annotations, "categories": CATEGORIES}
        path = self.root / ANNOTATIONS
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(doc, separators=(",", ":"), sort_keys=True))
        os.replace(tmp, path)
        return path


def _rounded(x, nd: int = 6):
    """Round floats recursively so the json is stable and compact."""
    if isinstance(x, float):
        return round(x, nd)
    if isinstance(x, dict):
        return {k: _rounded(v, nd) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_rounded(v, nd) for v in x]
    return x
