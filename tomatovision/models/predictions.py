"""A COCO results file replayed as a model: score another tool's predictions (detectron2, mmdetection,
ultralytics ``save_json``) exactly as a zoo model's.

The file is a list of ``{image_id, category_id, score, segmentation?, bbox?}`` (or a dict with that list under
``annotations`` and optional ``categories`` with names). ``segmentation`` is an RLE (``{size, counts}``,
compressed string or uncompressed list) or polygons; a record with only a ``bbox`` is a box detection (its mask
is the box, as a box detector's). Category ids map to our classes through ``classes`` ({file id or file
category name: our class}; default: the dataset's own category ids, which is what our ``predictions.json``
uses). Records of unmapped categories are left out and counted (``describe()["skipped_by_category"]``).

Images are matched by ``image_id`` (``match_by="id"``: the dataset's ids), or, for tools that keep no ids
(``match_by="file_name"``), by each record's ``file_name`` (or a string ``image_id``): the dataset's file name,
else a unique path suffix, base name or stem of it (:meth:`PredictionsFile.match_images`).
"""
from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from pathlib import Path, PurePosixPath

import numpy as np
from pycocotools import mask as mask_utils

from ..data.errors import DatasetError
from ..data.importers import segmentation_to_rle
from ..instances import CLASSES, Instance, Instances, coco_rle, stored_rle
from .base import Model

from ..engine.options import DEFAULT_SCORE_THRESHOLD as DEFAULT_THRESHOLD
from ..engine.options import MATCH_BY  # --match-by: the dataset's image ids, or the images' file names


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


def _norm(name: str) -> str:
    """A file name compared as a POSIX path: backslashes as slashes, no leading './'."""
    n = name.strip().replace("\\", "/")
    while n.startswith("./"):
        n = n[2:]
    return n


def _sample(values, k: int = 5) -> str:
    v = sorted(values, key=str)
    return repr(v[:k])[:-1] + (", ...]" if len(v) > k else "]")


class PredictionsFile(Model):
    """Instances of a COCO results file, returned by ``predict(frame)`` for ``frame.frame_id`` (the image id).

    ``match_by``: "id" (records name the dataset's image ids) or "file_name" (records name image files:
    matched to ids by :meth:`match_images`, which ``check_against`` calls, or right away when ``images``, the
    dataset's image records, are given)."""

    name = "predictions"

    def __init__(self, path: str | Path, dataset_categories: dict[int, str], classes: dict[str, str] | None = None,
                 score_threshold: float | None = None, match_by: str = "id", images: list[dict] | None = None):
        if match_by not in MATCH_BY:
            raise ValueError(f"match_by must be one of {MATCH_BY}, got {match_by!r}")
        self.path, self.match_by = Path(path), match_by
        self.weights_path = str(self.path)
        recs, names = self._read()
        mapping = self._mapping(dataset_categories, names, classes)
        self.by_key: dict = defaultdict(list)  # image id (or file name) -> [(record index, record)]
        skipped: Counter = Counter()
        for i, r in enumerate(recs):
            self._check(i, r)
            cls = mapping.get(int(r["category_id"]))
            if cls is None:
                skipped[int(r["category_id"])] += 1
                continue
            self.by_key[self._key(r)].append((i, {**r, "_class": cls}))
        if not recs:
            raise DatasetError(self.path, "<json>", "holds no prediction (an empty list): nothing to score")
        if not any(self.by_key.values()):
            raise DatasetError(self.path, "category_id", f"no prediction maps to a class: the file's categories "
                               f"{sorted(skipped)} are not mapped ({self._map_text(mapping)}); use --classes")
        self.has_file_names = any(isinstance(r, dict) and "file_name" in r for r in recs)
        self.skipped = {str(k): v for k, v in sorted(skipped.items())}
        named = set(dataset_categories) if classes is None else self._named(classes, names)
        self.unknown_categories = {str(k): v for k, v in sorted(skipped.items()) if k not in named}
        self.by_image: dict = self.by_key if match_by == "id" else defaultdict(list)
        self.unknown_names: list[str] = []
        present = {r["_class"] for v in self.by_key.values() for _, r in v}
        self.classes = tuple(c for c in CLASSES if c in present)  # the classes the file predicts (scored ones)
        self.device = "none (a predictions file)"
        self.mapping = mapping
        self.score_threshold = DEFAULT_THRESHOLD if score_threshold is None else float(score_threshold)
        self.threshold_source = ("given" if score_threshold is not None else
                                 f"default {DEFAULT_THRESHOLD} (a predictions file has no operating threshold)")
        self.n_records = len(recs)
        if images is not None and match_by == "file_name":
            self.match_images(images)

    # --- reading -------------------------------------------------------------------------------------------
    def _read(self) -> tuple[list, dict[int, str]]:
        try:
            doc = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DatasetError(self.path, "<file>", "predictions file not found") from None
        except IsADirectoryError:
            raise DatasetError(self.path, "<file>", "is a folder, not a predictions file (.json)") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise DatasetError(self.path, "<json>", f"not a JSON file: {e}") from None
        except RecursionError:
            raise DatasetError(self.path, "<json>", "nested too deeply to be a COCO results file") from None
        except OSError as e:  # permissions, a FIFO, an I/O error
            raise DatasetError(self.path, "<file>", f"cannot be read: {e.strerror or e}") from None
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
        out = {}
        for cid, v in zip(self._named(classes, names, ordered=True), classes.values()):
            if v != "-":
                out[cid] = v
        return out

    def _named(self, classes: dict[str, str], names: dict[int, str], ordered: bool = False):
        """The file category ids ``classes`` names (by id or by the file's category name)."""
        by_name = {v: k for k, v in names.items()}
        ids = []
        for k in classes:
            if k.lstrip("-").isdigit():
                ids.append(int(k))
            elif k in by_name:
                ids.append(by_name[k])
            else:
                raise DatasetError(self.path, "categories", f"--classes names {k!r}, which is neither a category id "
                                   f"nor a category name of the file {sorted(by_name)}")
        return ids if ordered else set(ids)

    @staticmethod
    def _map_text(mapping: dict[int, str]) -> str:
        return ", ".join(f"{k}={v}" for k, v in sorted(mapping.items())) or "nothing mapped"

    def _key(self, r: dict):
        if self.match_by == "id":
            return int(r["image_id"])
        name = r.get("file_name")
        return _norm(name if isinstance(name, str) and name.strip() else r["image_id"])

    def _check(self, i: int, r) -> None:
        where = f"[{i}]"
        if not isinstance(r, dict):
            raise DatasetError(self.path, where, "each prediction must be an object")
        keys = ("category_id",) if self.match_by == "file_name" else ("image_id", "category_id")
        for key in keys:
            v = r.get(key)
            if not isinstance(v, int) or isinstance(v, bool):
                hint = (" (file names? match them to the dataset's with --match-by file_name)"
                        if key == "image_id" and isinstance(v, str) else "")
                raise DatasetError(self.path, f"{where}.{key}", f"must be an integer, got {v!r}{hint}")
        if self.match_by == "file_name":
            name, iid = r.get("file_name"), r.get("image_id")
            if not (isinstance(name, str) and name.strip()) and not (isinstance(iid, str) and iid.strip()):
                raise DatasetError(self.path, f"{where}.file_name", f"--match-by file_name needs each prediction's "
                                   f"file_name (or its image_id as a file name string); got file_name {name!r}, "
                                   f"image_id {iid!r}")
        s = r.get("score")
        if not isinstance(s, (int, float)) or isinstance(s, bool) or not math.isfinite(s) or not 0 <= s <= 1:
            raise DatasetError(self.path, f"{where}.score", f"must be a number in [0, 1], got {s!r}")
        seg, box = r.get("segmentation"), r.get("bbox")
        if seg is None and box is None:
            raise DatasetError(self.path, where, "needs a segmentation (RLE or polygons) or a bbox")
        if box is not None and not (isinstance(box, list) and len(box) == 4
                                    and all(isinstance(b, (int, float)) and not isinstance(b, bool)
                                            and math.isfinite(b) for b in box)
                                    and box[2] >= 0 and box[3] >= 0):
            raise DatasetError(self.path, f"{where}.bbox", f"must be [x, y, w, h] with w, h >= 0, got {box!r}")
        if seg is not None and not (isinstance(seg, dict) and "size" in seg and "counts" in seg) \
                and not (isinstance(seg, list) and seg and all(isinstance(p, list) and len(p) >= 6 for p in seg)):
            raise DatasetError(self.path, f"{where}.segmentation", "must be an RLE {size, counts} or a list of "
                               "polygons [x1, y1, x2, y2, ...] (3 points or more)")

    # --- binding to the dataset ----------------------------------------------------------------------------
    def match_images(self, images: list[dict]) -> None:
        """``match_by="file_name"``: map each record's file name to an image id of ``images`` (the dataset's
        records): the same name, else the one image whose path ends with it (or that it ends with: a path from
        another machine), else the one image of that base name (or, for a name without an extension, stem).
        Names matching no image are counted (``unknown_names``); a name matching several is an error."""
        full = {_norm(str(r["file_name"])): int(r["id"]) for r in images}
        base, stem = defaultdict(list), defaultdict(list)
        for fn in full:
            p = PurePosixPath(fn)
            base[p.name].append(fn)
            stem[p.stem].append(fn)
        self.by_image, self.unknown_names = defaultdict(list), []
        for key, recs in self.by_key.items():
            fn = self._find(key, recs[0][0], full, base, stem)
            if fn is None:
                self.unknown_names.append(key)
            else:
                self.by_image[full[fn]].extend(recs)
        self.unknown_names.sort()

    def _find(self, name: str, i: int, full: dict, base: dict, stem: dict) -> str | None:
        if name in full:
            return name
        p = PurePosixPath(name)
        for table, k in ((base, p.name), (stem, p.stem if not p.suffix else None)):
            cands = table.get(k, []) if k else []
            if len(cands) > 1:  # several of that name: the one whose path ends with the record's (or contains it)
                cands = [c for c in cands if name.endswith("/" + c) or c.endswith("/" + name)]
                if len(cands) != 1:
                    raise DatasetError(self.path, f"[{i}].file_name", f"{name!r} matches several images of the "
                                       f"dataset ({_sample(table[k], 3)}): give the path as the dataset's "
                                       f"file_name has it")
            if cands:
                return cands[0]
        return None

    def check_against(self, ds, all_images: list[dict] | None = None) -> None:
        """Bind the file to the split ``ds`` scored (``all_images``: every image record of the dataset): at
        least one prediction must name one of its images (else an error that says what the ids look like);
        predictions of other splits' images and of ids (names) the dataset does not have are counted
        (``foreign_images``, ``unknown_images``); a box past its image by more than 1 px is an error naming
        the record and the image size (predictions made at another resolution, or normalised)."""
        images = list(all_images or ds.images)
        if self.match_by == "file_name":
            self.match_images(images)
        split_ids = {int(r["id"]): r for r in ds.images}
        every = {int(r["id"]) for r in images} | set(split_ids)
        mine = self.image_ids()
        if not mine & set(split_ids):
            raise DatasetError(self.path, "file_name" if self.match_by == "file_name" else "image_id",
                               self._nothing_matched(mine, split_ids, images))
        self.foreign_images = len(mine - set(split_ids))
        self.unknown_images = list(self.unknown_names) if self.match_by == "file_name" else sorted(mine - every)
        for img_id in sorted(mine & set(split_ids)):
            rec = split_ids[img_id]
            w, h = rec["width"], rec["height"]
            for i, r in self.by_image[img_id]:
                b = r.get("bbox")
                if b is not None and (b[0] < -1 or b[1] < -1 or b[0] + b[2] > w + 1 or b[1] + b[3] > h + 1):
                    raise DatasetError(self.path, f"[{i}].bbox", f"{b} lies outside image {img_id}'s {w}x{h} "
                                       f"pixels (predictions made at another image size, or normalised?)")

    def _nothing_matched(self, mine: set[int], split_ids: dict, images: list[dict]) -> str:
        """Why no prediction names an image of the split: what the file's ids (names) look like."""
        known = mine & {int(r["id"]) for r in images}
        if known:  # they name images, of other splits only
            return (f"no prediction names an image of this split: the file's images ({len(known)}) are all in other "
                    f"splits ({sorted({r.get('split') for r in images if int(r['id']) in known}, key=str)}); give "
                    f"their --split (or --split all)")
        if self.match_by == "file_name":
            return (f"no prediction's file name is an image of this dataset (the file's: {_sample(self.by_key)}; "
                    f"the dataset's: {_sample(r['file_name'] for r in images)})")
        keys = set(self.by_key)
        ids = sorted(int(r["id"]) for r in images)
        text = (f"no prediction names an image of this dataset/split (the file's ids: {_sample(keys)}, "
                f"{min(keys)}..{max(keys)}; the dataset's: {ids[0]}..{ids[-1]})")
        if min(keys) == 0 and {k + 1 for k in keys} & set(ids):
            text += "; the file's ids start at 0 (0-based?) while the dataset's start at 1"
        elif min(keys) > ids[-1] or max(keys) < ids[0]:
            text += "; ids of another dataset's numbering?"
        if self.has_file_names:
            text += "; the records carry file_name: match by it with --match-by file_name"
        else:
            text += ("; a tool that keeps no ids can write file names (file_name, or image_id as the file name) "
                     "and be matched with --match-by file_name")
        return text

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
                "records": self.n_records, "match_by": self.match_by,
                "category_map": {str(k): v for k, v in sorted(self.mapping.items())},
                "skipped_by_category": self.skipped,  # records left out: category id -> count
                "unknown_categories": self.unknown_categories,  # of those, ids neither the dataset nor --classes has
                "images_not_in_split": getattr(self, "foreign_images", None),  # predictions of other images
                "unknown_image_ids": getattr(self, "unknown_images", None)}  # ids (names) the dataset does not have


def summary_line(info: dict) -> str | None:
    """The line a run prints about a predictions file (``describe()``): what of it was not scored, and why;
    None for a model."""
    if "records" not in (info or {}):
        return None
    unknown = info.get("unknown_image_ids") or []
    what = "file names" if info.get("match_by") == "file_name" else "ids"
    line = (f"predictions file: {info['records']} records; images of other splits (not scored): "
            f"{info.get('images_not_in_split') or 0}; {what} the dataset does not have: {len(unknown)}"
            + (f" (e.g. {unknown[:5]})" if unknown else ""))
    skipped, new = info.get("skipped_by_category") or {}, info.get("unknown_categories") or {}
    if skipped:  # category id -> records left out; the unknown ones are neither the dataset's nor in --classes
        line += "; left out by category: " + ", ".join(
            f"{k} ({v} record{'' if v == 1 else 's'}{', unknown' if k in new else ''})" for k, v in skipped.items())
    if new:
        line += f"; unknown categories: {len(new)} (map them with --classes)"
    return line
