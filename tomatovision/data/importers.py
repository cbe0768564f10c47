"""Import plain COCO instance-segmentation datasets (e.g. Laboro Tomato) into the tomatovision format.

The result is an ``annotations.json`` in our schema (``schema.CATEGORIES``, RLE masks, pixel-edge boxes)
whose ``info.image_root`` points at the original image folder, so no image is copied. Imported images are
RGB-only: they have no ``depth_file``/``intrinsics`` and load with zero depth.
"""
from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image
from pycocotools import mask as mask_utils

from ..instances import CLASSES, check_rle, coco_rle, stored_rle
from .errors import DatasetError, Skip
from .loader import load, read_coco_json
from .schema import ANNOTATIONS, CATEGORIES, CATEGORY_ID, FORMAT_VERSION

# Laboro Tomato: {b = big, l = little (cherry)}_{ripeness}
LABORO = re.compile(r"^(?P<size>[bl])_(?P<ripeness>fully_ripened|half_ripened|green)$")
LABORO_SIZE = {"b": "big", "l": "little"}
ALIASES = {
    "fruit": "fruit", "fruits": "fruit", "tomato": "fruit", "tomatoes": "fruit",
    "peduncle": "peduncle", "peduncles": "peduncle", "pedicel": "peduncle", "pedicels": "peduncle",
    "stem": "main_stem", "stems": "main_stem", "main_stem": "main_stem", "mainstem": "main_stem",
    "calyx": "calyx", "calyxes": "calyx", "sepal": "calyx", "sepals": "calyx",
    "leaf": "leaf", "leaves": "leaf",
}
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


@dataclass
class ImportReport:
    """What an importer wrote and what it skipped (lenient mode) or left out (noted, not an error)."""

    path: Path
    images: int = 0
    annotations: int = 0
    skipped: list[Skip] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        lines = [f"wrote {self.path}: {self.images} images, {self.annotations} annotations, "
                 f"{len(self.skipped)} skipped"]
        lines += [f"  skipped {s}" for s in self.skipped] + [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def map_category(name: str, category_map: dict | None, file, fld: str) -> tuple[str, dict] | None:
    """Our (class, attributes) for a source category name; None drops the category (``category_map``).

    ``category_map`` values: a class name, None (drop), or ``{"class": name, "attributes": {...}}``;
    it takes precedence over the built-in rules (our own names, aliases such as ``stem`` -> ``main_stem``,
    and Laboro Tomato's ``{b,l}_{fully_ripened,half_ripened,green}`` -> ``fruit`` with ripeness and size).
    """
    if category_map and name in category_map:
        target = category_map[name]
        if target is None:
            return None
        cls, attrs = (target, {}) if isinstance(target, str) else (target.get("class"), target.get("attributes", {}))
        if cls not in CLASSES:
            raise ValueError(f"category_map[{name!r}]: unknown class {cls!r}; known: {CLASSES}")
        return cls, dict(attrs)
    key = re.sub(r"[\s\-]+", "_", str(name).strip().lower())
    m = LABORO.match(key)
    if m:
        return "fruit", {"ripeness": m["ripeness"], "size": LABORO_SIZE[m["size"]]}
    if key in ALIASES:
        return ALIASES[key], {}
    raise DatasetError(file, fld, f"unknown category {name!r}; known: {CLASSES} (and aliases, Laboro names); "
                                  f"pass category_map={{{name!r}: 'fruit' | ... | None}}")


def segmentation_to_rle(seg, h: int, w: int, file, fld: str) -> dict:
    """A COCO segmentation (polygon list, uncompressed or compressed RLE) as compressed RLE, str counts."""
    if isinstance(seg, list):
        if not seg:
            raise DatasetError(file, fld, "empty polygon list")
        for k, poly in enumerate(seg):
            if not (isinstance(poly, list) and len(poly) >= 6 and len(poly) % 2 == 0
                    and all(_is_number(x) and math.isfinite(x) for x in poly)):
                raise DatasetError(file, f"{fld}[{k}]", "polygon needs an even count of >= 6 finite numbers")
        rle = mask_utils.merge(mask_utils.frPyObjects(seg, h, w))
    elif isinstance(seg, dict):
        if seg.get("size") != [h, w]:
            raise DatasetError(file, f"{fld}.size", f"{seg.get('size')!r} is not the image's [{h}, {w}]")
        counts = seg.get("counts")
        if isinstance(counts, list):
            if not all(isinstance(c, int) and c >= 0 for c in counts) or sum(counts) != h * w:
                raise DatasetError(file, f"{fld}.counts", f"uncompressed RLE counts must be >= 0 and sum to {h * w}")
            rle = mask_utils.frPyObjects(seg, h, w)
        elif isinstance(counts, (str, bytes)):
            try:
                check_rle({"counts": counts}, h, w)
            except ValueError as e:
                raise DatasetError(file, f"{fld}.counts", f"compressed RLE string cannot be decoded: {e}") from None
            rle = coco_rle({"size": [h, w], "counts": counts})
        else:
            raise DatasetError(file, f"{fld}.counts", "must be an RLE string or a list of run lengths")
    else:
        raise DatasetError(file, fld, "missing (polygon list or RLE dict needed)")
    return stored_rle({"size": [h, w], "counts": rle["counts"]})


def rle_record(rle: dict) -> tuple[list[float], float]:
    """(bbox xywh on pixel edges, area) of an RLE with str counts."""
    r = coco_rle(rle)
    return [float(b) for b in mask_utils.toBbox(r)], float(mask_utils.area(r))


def image_size(path: Path, fld: str) -> tuple[int, int]:
    """(width, height) from the image header; DatasetError if missing or unreadable."""
    if not path.is_file():
        raise DatasetError(path, fld, "image file not found")
    try:
        with Image.open(path) as im:
            return im.size
    except Exception as e:  # PIL raises many types for unreadable files
        raise DatasetError(path, fld, f"not an image ({type(e).__name__}: {e})") from None


def new_doc(image_root: Path, source: dict) -> dict:
    return {"info": {"format": "tomatovision", "format_version": FORMAT_VERSION,
                     "image_root": str(Path(image_root).resolve()), "source": source},
            "licenses": [], "images": [], "annotations": [], "categories": CATEGORIES}


def check_import_out(out_dir: str | Path, overwrite: bool = False) -> Path:
    """``out_dir/annotations.json``, checked before an import reads anything: an existing one needs
    ``overwrite``; the folder must be makeable and writable (OutputError)."""
    from ..outputs import check_out_dir

    path = Path(out_dir) / ANNOTATIONS
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; refusing to overwrite (pass overwrite=True / --overwrite)")
    check_out_dir(out_dir, overwrite=True)  # a file on the way, a read-only parent: said now, not after the work
    return path


def write_annotations(out_dir: str | Path, doc: dict, overwrite: bool = False, protect: tuple = ()) -> Path:
    """Validate ``doc`` with the loader and write ``out_dir/annotations.json`` atomically.

    Refuses to replace an existing file unless ``overwrite``, and never replaces a file in ``protect``
    (the source annotations).
    """

    out_dir = Path(out_dir)
    path = check_import_out(out_dir, overwrite)
    if any(path.resolve() == Path(p).resolve() for p in protect):
        raise FileExistsError(f"{path} is the source annotation file; choose another output folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / ".annotations.import.json"
    tmp.write_text(json.dumps(doc, separators=(",", ":")))
    try:
        load(tmp, strict=True, check_images=False)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path


def import_coco(json_path: str | Path, image_dir: str | Path, out_dir: str | Path, category_map: dict | None = None,
                split: str | None = None, overwrite: bool = False, strict: bool = True) -> ImportReport:
    """Convert a plain COCO json (RGB images) to ``out_dir/annotations.json`` in our schema.

    Every segmentation becomes compressed RLE; boxes are recomputed from the masks. ``split`` is stored on
    every image. strict=False skips (and reports) bad images and annotations instead of raising.
    """
    json_path, image_dir = Path(json_path), Path(image_dir)
    check_import_out(out_dir, overwrite)
    if json_path.is_file() and not image_dir.is_dir():
        raise DatasetError(image_dir, "<image_dir>", "image folder not found")
    src = read_coco_json(json_path, "COCO annotation file")
    report = ImportReport(Path(out_dir) / ANNOTATIONS)

    def fail(e: DatasetError) -> None:
        if strict:
            raise e
        report.skipped.append(Skip(e.file, e.field, e.message))

    cats, dropped = {}, set()
    for k, c in enumerate(src["categories"]):
        if not isinstance(c, dict) or not isinstance(c.get("id"), int) or not isinstance(c.get("name"), str):
            raise DatasetError(json_path, f"categories[{k}]", "needs an integer id and a string name")
        if c["id"] in cats or c["id"] in dropped:
            raise DatasetError(json_path, f"categories[{k}].id", f"duplicate category id {c['id']}")
        target = map_category(c["name"], category_map, json_path, f"categories[{k}].name")
        if target is None:
            dropped.add(c["id"])
            report.notes.append(f"category {c['name']!r} dropped by category_map")
        else:
            cats[c["id"]] = target

    doc = new_doc(image_dir, {"type": "coco", "file": str(json_path.resolve()),
                              "categories": {c["name"]: list(cats.get(c["id"], (None, {})))
                                             for c in src["categories"] if isinstance(c, dict)}})
    images, seen = {}, set()
    for k, rec in enumerate(src["images"]):
        where = f"images[{k}]"
        try:
            if not isinstance(rec, dict) or not isinstance(rec.get("id"), int):
                raise DatasetError(json_path, f"{where}.id", "missing or not an integer")
            if rec["id"] in seen:
                raise DatasetError(json_path, f"{where}.id", f"duplicate image id {rec['id']}")
            seen.add(rec["id"])
            if not isinstance(rec.get("file_name"), str):
                raise DatasetError(json_path, f"{where}.file_name", "missing or not a string")
            size = image_size(image_dir / rec["file_name"], f"{where}.file_name")
            if (rec.get("width"), rec.get("height")) != size:
                raise DatasetError(json_path, f"{where}.width/height", f"{rec.get('width')!r}x{rec.get('height')!r} "
                                   f"differs from the image file's {size[0]}x{size[1]}")
        except DatasetError as e:
            fail(e)
            continue
        out = {"id": rec["id"], "file_name": rec["file_name"], "width": size[0], "height": size[1]}
        if split is not None:
            out["split"] = split
        images[rec["id"]] = out

    # a box set: no annotation has a segmentation (COCO detection files) -> a box-only dataset
    box_only = bool(src["annotations"]) and not any(isinstance(a, dict) and a.get("segmentation")
                                                    for a in src["annotations"])
    if box_only:
        doc["info"]["masks"] = False
        report.notes.append("no annotation has a segmentation: imported as a box-only dataset (no mask metric)")
    ann_ids = set()
    for k, a in enumerate(src["annotations"]):
        where = f"annotations[{k}]"
        try:
            if not isinstance(a, dict) or not isinstance(a.get("id"), int):
                raise DatasetError(json_path, f"{where}.id", "missing or not an integer")
            if a["id"] in ann_ids:
                raise DatasetError(json_path, f"{where}.id", f"duplicate annotation id {a['id']}")
            ann_ids.add(a["id"])
            if a.get("category_id") in dropped:
                continue
            if a.get("category_id") not in cats:
                raise DatasetError(json_path, f"{where}.category_id", f"unknown category id {a.get('category_id')!r}")
            if a.get("image_id") not in seen:
                raise DatasetError(json_path, f"{where}.image_id", f"no image with id {a.get('image_id')!r}")
            if a["image_id"] not in images:
                continue  # its image was skipped (and reported)
            rec = images[a["image_id"]]
            if box_only:
                rle, bbox = None, _coco_box(a.get("bbox"), rec, json_path, f"{where}.bbox")
                area = bbox[2] * bbox[3]
            else:
                rle = segmentation_to_rle(a.get("segmentation"), rec["height"], rec["width"], json_path,
                                          f"{where}.segmentation")
                bbox, area = rle_record(rle)
                if area == 0:
                    raise DatasetError(json_path, f"{where}.segmentation", "empty mask (polygon outside the image?)")
        except DatasetError as e:
            fail(e)
            continue
        cls, attrs = cats[a["category_id"]]
        extra = a.get("attributes") if isinstance(a.get("attributes"), dict) else {}
        ann = {"id": a["id"], "image_id": a["image_id"], "category_id": CATEGORY_ID[cls],
               **({} if rle is None else {"segmentation": rle}),
               "bbox": bbox, "area": area, "iscrowd": int(bool(a.get("iscrowd", 0)))}
        if attrs or extra:
            ann["attributes"] = {**extra, **attrs}
        doc["annotations"].append(ann)
    doc["images"] = list(images.values())
    doc["info"]["import_skipped"] = [str(s) for s in report.skipped]
    report.images, report.annotations = len(doc["images"]), len(doc["annotations"])
    report.path = write_annotations(out_dir, doc, overwrite, protect=(json_path,))
    return report


def _coco_box(bbox, rec: dict, file, fld: str) -> list[float]:
    """A COCO ``[x, y, w, h]`` box checked against its image (finite, w and h > 0, inside by 0.5 px)."""
    if not (isinstance(bbox, list) and len(bbox) == 4 and all(_is_number(b) and math.isfinite(b) for b in bbox)):
        raise DatasetError(file, fld, f"must be 4 finite numbers [x, y, w, h], got {bbox!r}")
    x, y, w, h = (float(b) for b in bbox)
    if w <= 0 or h <= 0:
        raise DatasetError(file, fld, f"width and height must be > 0, got {bbox}")
    if x < -0.5 or y < -0.5 or x + w > rec["width"] + 0.5 or y + h > rec["height"] + 0.5:
        raise DatasetError(file, fld, f"{bbox} lies outside the {rec['width']}x{rec['height']} image")
    return [max(x, 0.0), max(y, 0.0), min(w, rec["width"] - max(x, 0.0)), min(h, rec["height"] - max(y, 0.0))]


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
