"""Ultralytics YOLO segmentation (or detection) layout <-> tomatovision format.

Layout: ``data.yaml`` (``names``, split paths), ``images/<split>/*.png|jpg`` and ``labels/<split>/<stem>.txt``
with one instance per line, ``cls x1 y1 x2 y2 ...`` (polygon vertices normalised by width and height).
Images directly under ``images/`` (no split folder) have no split. Polygon vertices are pixel centres
(the convention of ultralytics' ``cv2.findContours`` export and ``cv2.fillPoly`` rasterisation). Detection
labels (``cls cx cy w h``, normalised) import as a box-only dataset (``info.masks: false``).
"""
from __future__ import annotations

import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import yaml
from scipy.spatial import cKDTree

from ..instances import CORE_CLASSES, decode_mask, encode_mask
from ..outputs import atomic_dir
from .errors import DatasetError, Skip
from .importers import (IMAGE_SUFFIXES, ImportReport, check_import_out, image_size, map_category, new_doc,
                        rle_record, write_annotations)
from .schema import CATEGORY_ID

DATA_YAML = "data.yaml"
SPLIT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def mask_to_polygon(mask: np.ndarray) -> np.ndarray | None:
    """One polygon (N >= 3, 2) in pixel coordinates covering a binary mask; None for an empty mask.

    The external contours (``cv2.findContours``, RETR_EXTERNAL) are joined, largest first, into one polygon
    by zero-width bridges between their nearest vertices (as ultralytics merges multi-part COCO
    segments); holes are not kept. Fewer than 3 vertices (a 1-px line or dot) are repeated up to 3.
    """
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    parts = [c.reshape(-1, 2).astype(np.float64) for c in contours]
    parts.sort(key=lambda c: (-cv2.contourArea(c.astype(np.float32)), -len(c)))
    poly = parts[0]
    for part in parts[1:]:
        dist, near = cKDTree(poly).query(part)
        k = int(np.argmin(dist))
        j = int(near[k])
        loop = np.roll(part, -k, axis=0)
        poly = np.concatenate([poly[:j + 1], loop, loop[:1], poly[j:]])
    while len(poly) < 3:
        poly = np.concatenate([poly, poly[:1]])
    return poly


def polygon_to_mask(poly_px: np.ndarray, h: int, w: int) -> np.ndarray:
    """Rasterise a pixel-coordinate polygon (N, 2) like ultralytics does (``cv2.fillPoly``, boundary included)."""
    pts = np.rint(np.asarray(poly_px, float)).astype(np.int32)
    pts[:, 0] = np.clip(pts[:, 0], 0, w - 1)
    pts[:, 1] = np.clip(pts[:, 1], 0, h - 1)
    m = np.zeros((h, w), np.uint8)
    cv2.fillPoly(m, [pts.reshape(-1, 1, 2)], 1)
    return m.astype(bool)


@dataclass
class ExportReport:
    """What ``export_yolo_seg`` wrote; ``dropped`` lists instances that have no polygon (empty masks)."""

    root: Path
    images: dict = field(default_factory=dict)  # split folder -> count
    instances: dict = field(default_factory=dict)  # class -> count
    dropped: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        lines = [f"wrote {self.root}: images {self.images}, instances {self.instances}, {len(self.dropped)} dropped"]
        return "\n".join(lines + [f"  dropped {d}" for d in self.dropped])


def export_yolo_seg(dataset, out_dir: str | Path, classes: Sequence[str] = CORE_CLASSES,
                    splits: Sequence[str] | None = None, link: bool = True, overwrite: bool = False) -> ExportReport:
    """Write a dataset (``Dataset`` or folder) in the ultralytics segmentation layout with ``data.yaml``.

    Class index = position in ``classes``; other classes are left out. ``splits`` None exports every image;
    images without a split go directly under ``images/``. Images are symlinked (``link``) or copied. The folder
    is built beside ``out_dir`` and renamed into place (``tomatovision.outputs.atomic_dir``): a non-empty
    ``out_dir`` needs ``overwrite`` (which replaces it whole) and may not overlap the dataset.
    """
    from .loader import Dataset, load

    ds = dataset if isinstance(dataset, Dataset) else load(dataset)
    unknown = [c for c in classes if c not in CATEGORY_ID]
    if unknown or not classes:
        raise ValueError(f"classes must be a non-empty subset of {list(CATEGORY_ID)}, got {list(classes)}")
    recs = [r for r in ds.images if splits is None or r.get("split") in splits]
    if not recs:
        raise DatasetError(ds.annotations_path, "images[].split", f"no image in splits {list(splits or [])}")
    for rec in recs:  # a split names a folder of the export: never a path
        sub = rec.get("split")
        if sub is not None and not (isinstance(sub, str) and SPLIT_NAME.fullmatch(sub) and ".." not in sub):
            raise DatasetError(ds.annotations_path, f"images[id={rec['id']}].split",
                               f"{sub!r} is not a split name (letters, digits, '_', '-', '.'; no path)")
    final = Path(out_dir).absolute()
    named = sorted({r["split"] for r in recs if r.get("split")})
    data = {"path": str(final), **{s: f"images/{s}" for s in named}}
    if not named:
        data.update(train="images", val="images")
    data["names"] = {i: c for i, c in enumerate(classes)}
    with atomic_dir(final, overwrite, inputs=(ds.root, ds.image_root)) as out:
        report = _write_yolo(ds, recs, out, classes, link)
        (out / DATA_YAML).write_text(yaml.safe_dump(data, sort_keys=False))
    report.root = final
    return report


def _write_yolo(ds, recs: list[dict], out: Path, classes: Sequence[str], link: bool) -> ExportReport:
    index = {c: i for i, c in enumerate(classes)}
    report = ExportReport(out, {}, {c: 0 for c in classes})
    for rec in recs:
        sub = rec.get("split") or ""
        img_dir, lbl_dir = out / "images" / sub, out / "labels" / sub
        img_dir.mkdir(parents=True, exist_ok=True)
        lbl_dir.mkdir(parents=True, exist_ok=True)
        src = ds.image_root / rec["file_name"]
        if not src.is_file():
            raise DatasetError(src, "file_name", "image file not found")
        dst = img_dir / f"{rec['id']:06d}{src.suffix.lower()}"
        _place(src, dst, link)
        w, h = rec["width"], rec["height"]
        lines = []
        for a in ds.anns.get(rec["id"], []):
            cls = ds.cat_names[a["category_id"]]
            if cls not in index:
                continue
            poly = mask_to_polygon(decode_mask(a["_rle"]))
            if poly is None:
                report.dropped.append(f"annotation {a['id']} (image {rec['id']}, {cls}): empty mask")
                continue
            xy = (poly / [w, h]).ravel()
            lines.append(f"{index[cls]} " + " ".join(f"{v:.6f}" for v in xy))
            report.instances[cls] += 1
        (lbl_dir / f"{dst.stem}.txt").write_text("".join(f"{ln}\n" for ln in lines))
        key = sub or "(none)"
        report.images[key] = report.images.get(key, 0) + 1
    return report


def _place(src: Path, dst: Path, link: bool) -> None:
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    if link:
        try:
            os.symlink(src.resolve(), dst)
            return
        except OSError:
            pass  # no symlinks on this filesystem: copy
    shutil.copy2(src, dst)


def import_yolo_seg(root: str | Path, out_dir: str | Path, category_map: dict | None = None,
                    overwrite: bool = False, strict: bool = True) -> ImportReport:
    """Convert an ultralytics segmentation dataset to ``out_dir/annotations.json`` (polygons -> RLE).

    The split of an image is the name of its folder under ``images/``. An image without a label file is
    a background image (noted in the report). Class names map as in ``importers.map_category``.
    """
    root = Path(root)
    check_import_out(out_dir, overwrite)
    yml = root / DATA_YAML
    if not yml.is_file():
        raise DatasetError(yml, "<file>", "data.yaml not found")
    try:
        data = yaml.safe_load(yml.read_text())
    except yaml.YAMLError as e:
        raise DatasetError(yml, "<yaml>", f"not valid YAML: {e}") from None
    names = data.get("names") if isinstance(data, dict) else None
    if isinstance(names, list):
        names = dict(enumerate(names))
    if not isinstance(names, dict) or not names or not all(isinstance(k, int) for k in names):
        raise DatasetError(yml, "names", "missing, or not a list / {index: name} mapping")
    classes = {i: map_category(n, category_map, yml, f"names[{i}]") for i, n in names.items()}
    img_root = root / "images"
    if not img_root.is_dir():
        raise DatasetError(img_root, "<images>", "images/ folder not found")
    files = [(None, p) for p in sorted(img_root.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES]
    for d in sorted(p for p in img_root.iterdir() if p.is_dir()):
        files += [(d.name, p) for p in sorted(d.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES]
    if not files:
        raise DatasetError(img_root, "<images>", f"no image ({'/'.join(IMAGE_SUFFIXES)}) found")
    report = ImportReport(Path(out_dir))
    doc = new_doc(root, {"type": "yolo-seg", "file": str(yml.resolve()),
                         "categories": {n: list(classes[i] or (None, {})) for i, n in names.items()}})
    no_label = 0
    kinds: dict[str, Path] = {}  # "box" / "polygon" -> first label file with one
    for split, path in files:
        rel = path.relative_to(root).as_posix()
        try:
            w, h = image_size(path, "image")
            label = root / "labels" / (split or "") / f"{path.stem}.txt"
            anns = _read_label(label, classes, h, w) if label.is_file() else []
        except DatasetError as e:
            if strict:
                raise
            report.skipped.append(Skip(e.file, e.field, e.message))
            continue
        no_label += not label.is_file()
        image_id = len(doc["images"]) + 1
        rec = {"id": image_id, "file_name": rel, "width": w, "height": h}
        if split is not None:
            rec["split"] = split
        doc["images"].append(rec)
        for cls, attrs, mask in anns:
            kind = "box" if isinstance(mask, list) else "polygon"
            kinds.setdefault(kind, label)
            if len(kinds) > 1:
                raise DatasetError(label, "labels", f"mixes boxes (e.g. {kinds['box']}) and polygons (e.g. "
                                   f"{kinds['polygon']}): import boxes and polygons as two datasets")
            if kind == "box":
                ann = {"id": len(doc["annotations"]) + 1, "image_id": image_id, "category_id": CATEGORY_ID[cls],
                       "bbox": mask, "area": mask[2] * mask[3], "iscrowd": 0}
            else:
                rle = encode_mask(mask)
                bbox, area = rle_record(rle)
                ann = {"id": len(doc["annotations"]) + 1, "image_id": image_id, "category_id": CATEGORY_ID[cls],
                       "segmentation": rle, "bbox": bbox, "area": area, "iscrowd": 0}
            if attrs:
                ann["attributes"] = attrs
            doc["annotations"].append(ann)
    if no_label:
        report.notes.append(f"{no_label} images have no label file (background images)")
    if "box" in kinds:  # detection labels: a box-only dataset
        doc["info"]["masks"] = False
        doc["info"]["source"]["type"] = "yolo-detect"
        report.notes.append("detection labels (boxes): a box-only dataset (no mask metric)")
    doc["info"]["import_skipped"] = [str(s) for s in report.skipped]
    report.images, report.annotations = len(doc["images"]), len(doc["annotations"])
    report.path = write_annotations(out_dir, doc, overwrite)
    return report


def _read_label(path: Path, classes: dict, h: int, w: int) -> list[tuple[str, dict, np.ndarray | list]]:
    """(class, attributes, mask) per line of a YOLO segmentation label file; for a detection line
    (``cls cx cy w h``) the third item is the pixel-edge box [x, y, w, h] instead of a mask."""
    out = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        tok = line.split()
        if not tok:
            continue
        fld = f"line {n}"
        try:
            cls, xy = int(tok[0]), np.array([float(t) for t in tok[1:]])
        except ValueError:
            raise DatasetError(path, fld, f"not 'cls x1 y1 x2 y2 ...' numbers: {line[:60]!r}") from None
        if cls not in classes:
            raise DatasetError(path, f"{fld}.class", f"class index {cls} not in data.yaml names {sorted(classes)}")
        if len(xy) == 4:  # a detection label: cx cy w h, normalised
            if not np.isfinite(xy).all() or (xy < -1e-6).any() or (xy > 1 + 1e-6).any() or (xy[2:] <= 0).any():
                raise DatasetError(path, fld, "box 'cls cx cy w h' must be normalised to [0, 1] with w, h > 0")
            cx, cy, bw, bh = xy * [w, h, w, h]
            x0, y0, x1, y1 = max(cx - bw / 2, 0.0), max(cy - bh / 2, 0.0), min(cx + bw / 2, w), min(cy + bh / 2, h)
            if x1 <= x0 or y1 <= y0:
                raise DatasetError(path, fld, f"box {list(xy)} has no area inside the image")
            if classes[cls] is not None:
                out.append((classes[cls][0], classes[cls][1], [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]))
            continue
        if len(xy) < 6 or len(xy) % 2:
            raise DatasetError(path, fld, f"polygon needs an even count of >= 6 coordinates, got {len(xy)}")
        if not np.isfinite(xy).all() or (xy < -1e-6).any() or (xy > 1 + 1e-6).any():
            raise DatasetError(path, fld, "coordinates must be normalised to [0, 1]")
        if classes[cls] is None:
            continue  # dropped by category_map
        mask = polygon_to_mask(xy.reshape(-1, 2) * [w, h], h, w)
        out.append((classes[cls][0], classes[cls][1], mask))
    return out
