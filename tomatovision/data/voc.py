"""Pascal VOC detection sets (``Annotations/*.xml``, ``JPEGImages/``, ``ImageSets/Main/<split>.txt``) ->
a box-only tomatovision dataset (``info.masks: false``: each instance's mask is its filled box, and no mask
metric is computed on it).

Boxes: VOC's ``<bndbox>`` holds 1-based inclusive pixel indices (``xmin = 1`` is the first column), so the
pixel-edge box is ``[xmin - 1, ymin - 1, xmax - (xmin - 1), ymax - (ymin - 1)]`` (the devkit's and
torchvision's reading). A corner past the image by at most one pixel (VOC writers disagree on 0- or 1-based
corners) is clipped and counted; further out is an error. ``difficult`` objects become COCO crowd regions
(``iscrowd: 1``, attribute ``difficult``): VOC's own evaluation ignores them, neither hit nor miss.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

from .errors import DatasetError, Skip
from .importers import (IMAGE_SUFFIXES, ImportReport, check_import_out, image_size, map_category, new_doc,
                        write_annotations)
from .schema import CATEGORY_ID

SPLITS = ("train", "val", "test")


def _text(el, tag: str, file: Path, where: str) -> str:
    child = el.find(tag)
    if child is None or child.text is None or not child.text.strip():
        raise DatasetError(file, f"{where}/{tag}", "missing")
    return child.text.strip()


def _number(el, tag: str, file: Path, where: str) -> float:
    raw = _text(el, tag, file, where)
    try:
        v = float(raw)
    except ValueError:
        raise DatasetError(file, f"{where}/{tag}", f"not a number: {raw!r}") from None
    if not math.isfinite(v):
        raise DatasetError(file, f"{where}/{tag}", f"not a finite number: {raw!r}")
    return v


def read_voc_xml(path: Path, image_dir: Path) -> dict:
    """One VOC annotation: ``{file, width, height, objects: [{name, box (x, y, w, h pixel edges), difficult,
    truncated, clipped}]}``; DatasetError naming the file and the element."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise DatasetError(path, "<xml>", f"not valid XML: {e}") from None
    except OSError as e:
        raise DatasetError(path, "<file>", f"cannot be read ({e.strerror})") from None
    if root.tag != "annotation":
        raise DatasetError(path, "<xml>", f"root element is <{root.tag}>, not <annotation>")
    name = _text(root, "filename", path, "annotation")
    if Path(name).name != name or "\x00" in name:
        raise DatasetError(path, "annotation/filename", f"{name!r} is not a file name inside the image folder")
    size = root.find("size")
    if size is None:
        raise DatasetError(path, "annotation/size", "missing")
    w, h = _number(size, "width", path, "annotation/size"), _number(size, "height", path, "annotation/size")
    if w <= 0 or h <= 0 or w != int(w) or h != int(h):
        raise DatasetError(path, "annotation/size", f"width / height must be positive integers, got {w} x {h}")
    w, h = int(w), int(h)
    real = image_size(image_dir / name, "annotation/filename")
    if real != (w, h):
        raise DatasetError(path, "annotation/size", f"{w}x{h} differs from the image file's {real[0]}x{real[1]} "
                                                    f"({image_dir / name})")
    objects = []
    for k, obj in enumerate(root.findall("object")):
        where = f"annotation/object[{k}]"
        cls = _text(obj, "name", path, where)
        bb = obj.find("bndbox")
        if bb is None:
            raise DatasetError(path, f"{where}/bndbox", "missing")
        x0, y0, x1, y1 = (_number(bb, t, path, f"{where}/bndbox") for t in ("xmin", "ymin", "xmax", "ymax"))
        if x1 < x0 or y1 < y0:
            raise DatasetError(path, f"{where}/bndbox", f"xmax < xmin or ymax < ymin: {[x0, y0, x1, y1]}")
        left, top, right, bottom = x0 - 1, y0 - 1, x1, y1  # 1-based inclusive indices -> pixel edges
        if left < -1 or top < -1 or right > w + 1 or bottom > h + 1:
            raise DatasetError(path, f"{where}/bndbox", f"{[x0, y0, x1, y1]} lies outside the {w}x{h} image")
        clipped = left < 0 or top < 0 or right > w or bottom > h
        left, top, right, bottom = max(left, 0.0), max(top, 0.0), min(right, float(w)), min(bottom, float(h))
        flags = {}
        for tag in ("difficult", "truncated"):
            el = obj.find(tag)
            raw = el.text.strip() if el is not None and el.text else "0"
            if raw not in ("0", "1"):
                raise DatasetError(path, f"{where}/{tag}", f"must be 0 or 1, got {raw!r}")
            flags[tag] = raw == "1"
        objects.append({"name": cls, "box": [left, top, right - left, bottom - top], "clipped": clipped, **flags})
    return {"file": name, "width": w, "height": h, "objects": objects}


def voc_splits(root: Path) -> dict[str, str]:
    """stem -> split from ``ImageSets/Main/{train,val,test}.txt`` (empty when there are none); a stem in two
    lists is an error."""
    out: dict[str, str] = {}
    for s in SPLITS:
        f = root / "ImageSets" / "Main" / f"{s}.txt"
        if not f.is_file():
            continue
        for line_no, line in enumerate(f.read_text().splitlines(), 1):
            stem = line.split()[0] if line.split() else ""
            if not stem:
                continue
            if stem in out and out[stem] != s:
                raise DatasetError(f, f"line {line_no}", f"{stem!r} is in both {out[stem]} and {s}")
            out[stem] = s
    return out


def import_voc(root: str | Path, out_dir: str | Path, category_map: dict | None = None,
               splits: dict[str, str] | None = None, split: str | None = None, overwrite: bool = False,
               strict: bool = True, source: dict | None = None) -> ImportReport:
    """Convert a VOC folder to ``out_dir/annotations.json`` (box-only; images stay where they are).

    Splits: ``splits`` (stem -> split, e.g. a de-duplicated split file), else ``split`` for every image, else
    ``ImageSets/Main``; an image in none of them has no split. VOC class names map like COCO's
    (``tomato`` -> ``fruit``; ``category_map`` overrides). strict=False skips and reports bad files."""
    root = Path(root)
    check_import_out(out_dir, overwrite)
    ann_dir, img_dir = root / "Annotations", root / "JPEGImages"
    for d, what in ((ann_dir, "Annotations"), (img_dir, "JPEGImages")):
        if not d.is_dir():
            raise DatasetError(d, "<folder>", f"a Pascal VOC folder needs {what}/ (got {root})")
    if split is not None and split not in SPLITS:
        raise DatasetError(root, "--split", f"{split!r} is not a split name; use one of {list(SPLITS)}")
    if splits is not None:
        bad = sorted({v for v in splits.values() if v not in SPLITS})
        if bad:
            raise DatasetError(root, "splits", f"{bad} are not split names; use {list(SPLITS)}")
    listed = splits if splits is not None else ({} if split is not None else voc_splits(root))
    report = ImportReport(Path(out_dir) / "annotations.json")
    doc = new_doc(img_dir, {"type": "voc", "folder": str(root.resolve()), **(source or {})})
    doc["info"]["masks"] = False
    cats: dict[str, tuple[str, dict] | None] = {}
    n_clipped = n_difficult = 0
    xmls = sorted(ann_dir.glob("*.xml"), key=lambda p: (len(p.stem), p.stem))
    if not xmls:
        raise DatasetError(ann_dir, "<folder>", "holds no .xml annotation file")
    for xml in xmls:
        try:
            rec = read_voc_xml(xml, img_dir)
            if Path(rec["file"]).suffix.lower() not in IMAGE_SUFFIXES:
                raise DatasetError(xml, "annotation/filename", f"{rec['file']!r} is not an image file name")
        except DatasetError as e:
            if strict:
                raise
            report.skipped.append(Skip(e.file, e.field, e.message))
            continue
        img_id = len(doc["images"]) + 1
        im = {"id": img_id, "file_name": rec["file"], "width": rec["width"], "height": rec["height"]}
        sp = split or listed.get(xml.stem)
        if sp is not None:
            im["split"] = sp
        doc["images"].append(im)
        for k, o in enumerate(rec["objects"]):
            if o["name"] not in cats:
                cats[o["name"]] = map_category(o["name"], category_map, xml, f"annotation/object[{k}]/name")
                if cats[o["name"]] is None:
                    report.notes.append(f"class {o['name']!r} dropped by the class map")
            target = cats[o["name"]]
            if target is None:
                continue
            cls, attrs = target
            x, y, bw, bh = o["box"]
            attrs = {**attrs, **({"difficult": True} if o["difficult"] else {}),
                     **({"truncated": True} if o["truncated"] else {})}
            ann = {"id": len(doc["annotations"]) + 1, "image_id": img_id, "category_id": CATEGORY_ID[cls],
                   "bbox": [x, y, bw, bh], "area": bw * bh, "iscrowd": int(o["difficult"])}
            if attrs:
                ann["attributes"] = attrs
            doc["annotations"].append(ann)
            n_clipped += o["clipped"]
            n_difficult += o["difficult"]
    if n_clipped:
        report.notes.append(f"{n_clipped} boxes reached one pixel past the image and were clipped to it")
    if n_difficult:
        report.notes.append(f"{n_difficult} 'difficult' objects kept as crowd regions (ignored in scoring)")
    unsplit = sum("split" not in im for im in doc["images"])
    if unsplit and (listed or split):
        report.notes.append(f"{unsplit} images are in no split list")
    doc["info"]["source"]["classes"] = {k: (None if v is None else v[0]) for k, v in cats.items()}
    doc["info"]["import_skipped"] = [str(s) for s in report.skipped]
    report.images, report.annotations = len(doc["images"]), len(doc["annotations"])
    if not doc["images"]:
        raise DatasetError(ann_dir, "<folder>", "no annotation could be read (all skipped)")
    report.path = write_annotations(out_dir, doc, overwrite)
    return report
