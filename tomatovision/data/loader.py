"""Load and validate a dataset folder (``tomatovision.data.load``)."""
from __future__ import annotations

import json
import math
import os
import re
import stat
from collections import Counter, defaultdict
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from ..camera import CameraIntrinsics
from ..frame import RGBDFrame
from ..instances import CLASSES, Instance, Instances, check_rle, coco_rle, stored_rle
from ..labels import FruitLabel
from .errors import DatasetError, Skip
from .sample import Sample
from .schema import ANNOTATIONS, INTRINSICS_FIELDS


class Dataset:
    """A validated dataset: image records, annotations grouped by image, lazy frame loading."""

    def __init__(self, root: Path, doc: dict, images: list[dict], anns: dict[int, list[dict]],
                 cat_names: dict[int, str], skipped: list[Skip], image_root: Path):
        self.root, self.doc, self.images, self.anns = root, doc, images, anns
        self.cat_names, self.skipped, self.image_root = cat_names, skipped, image_root
        self.annotations_path = root / ANNOTATIONS

    def __len__(self) -> int:
        return len(self.images)

    def __repr__(self) -> str:
        splits = Counter(str(r.get("split")) for r in self.images)
        info = self.doc.get("info", {})
        name = info.get("card") or self.root.name
        return (f"Dataset({name!r}, {len(self)} images ({', '.join(f'{k} {v}' for k, v in sorted(splits.items()))}), "
                f"{sum(len(self.anns.get(r['id'], [])) for r in self.images)} annotations, "
                f"classes {sorted(set(self.cat_names.values()))}, root={str(self.root)!r}"
                + (f", {len(self.skipped)} skipped" if self.skipped else "") + ")")

    def __getitem__(self, i: int) -> Sample:
        return self.sample(self.images[i])

    def __iter__(self):
        for rec in self.images:
            yield self.sample(rec)

    @property
    def has_masks(self) -> bool:
        """False for a box-only dataset (``info.masks: false``, e.g. an import of Pascal VOC or YOLO boxes):
        its instances' masks are their filled boxes, and no mask metric is computed on it."""
        return self.doc.get("info", {}).get("masks", True) is not False

    @property
    def has_depth(self) -> bool:
        return all("depth_file" in r for r in self.images)

    def split(self, name: str | None) -> "Dataset":
        """The images of one split (all images if ``name`` is None or 'all')."""
        if name in (None, "all"):
            return self
        imgs = [r for r in self.images if r.get("split") == name]
        if not imgs:
            raise DatasetError(self.annotations_path, "images[].split", f"no image in split {name!r}; "
                               f"splits: {sorted({str(r.get('split')) for r in self.images})}")
        return Dataset(self.root, self.doc, imgs, self.anns, self.cat_names, self.skipped, self.image_root)

    def fruit_labels(self) -> list[tuple[int, FruitLabel]]:
        """(image_id, label) of every fruit with a 3D label."""
        out = []
        for rec in self.images:
            for a in self.anns.get(rec["id"], []):
                if "fruit_3d" in a:
                    out.append((rec["id"], FruitLabel.from_dict(a["fruit_3d"])))
        return out

    def coco_dict(self) -> dict:
        """A plain COCO dict of this subset (for pycocotools / faster-coco-eval)."""
        ids = {r["id"] for r in self.images}
        return {"images": [dict(r) for r in self.images],
                "annotations": [a for i in ids for a in self.anns.get(i, [])],
                "categories": self.doc["categories"], "info": self.doc.get("info", {})}

    def intrinsics(self, rec: dict) -> CameraIntrinsics:
        if "intrinsics" in rec:
            return CameraIntrinsics.from_dict(rec["intrinsics"])
        return CameraIntrinsics(float(rec["width"]), float(rec["width"]), rec["width"] / 2, rec["height"] / 2,
                                int(rec["width"]), int(rec["height"]), 1e-3, "unknown")

    def sample(self, rec: dict) -> Sample:
        intr = self.intrinsics(rec)
        rgb = read_rgb(self.image_root / rec["file_name"], "file_name")
        if "depth_file" in rec:
            raw = read_depth(self.image_root / rec["depth_file"], "depth_file")
            depth = raw.astype(np.float32) * np.float32(intr.depth_scale)
        else:
            depth = np.zeros((intr.height, intr.width), np.float32)
        frame = RGBDFrame(rgb, depth, intr, rec["id"])
        inst = Instances(image_size=(intr.height, intr.width))
        fruits = []
        for a in self.anns.get(rec["id"], []):
            attrs = {**a.get("attributes", {}), **({"mask_from": "box"} if a.get("_mask_from_box") else {})}
            inst.append(Instance(self.cat_names[a["category_id"]], a["_rle"], tuple(a["bbox"]), a.get("score"),
                                 a.get("fruit_id"), a["id"], attrs))
            if "fruit_3d" in a:
                fruits.append(FruitLabel.from_dict(a["fruit_3d"]))
        return Sample(rec["id"], frame, inst, fruits, rec.get("split"), rec["file_name"])

    def report(self) -> str:
        """What a lenient load skipped."""
        if not self.skipped:
            return "0 skipped"
        return f"{len(self.skipped)} skipped:\n" + "\n".join(f"  {s}" for s in self.skipped)


def read_rgb(path: Path, field: str) -> np.ndarray:
    check_regular_file(path, field, "image file")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if img is None:
        raise DatasetError(path, field, "image cannot be decoded (corrupt or not an image)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_depth(path: Path, field: str) -> np.ndarray:
    check_regular_file(path, field, "depth file")
    d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if d is None:
        raise DatasetError(path, field, "depth image cannot be decoded (corrupt or not an image)")
    if d.dtype != np.uint16 or d.ndim != 2:
        raise DatasetError(path, field, f"depth must be single-channel uint16, got {d.dtype} with shape {d.shape}")
    return d


def read_coco_json(path: Path, what: str) -> dict:
    """A COCO json with ``images``, ``annotations`` and ``categories`` lists; DatasetError naming the field."""
    if not path.is_file():
        raise DatasetError(path, "<file>", f"{what} not found")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(path, "<json>", f"not valid JSON: {e}") from None
    except RecursionError:
        raise DatasetError(path, "<json>", "not valid JSON: nested too deeply") from None
    if not isinstance(doc, dict):
        raise DatasetError(path, "<json>", "top level must be an object")
    for key in ("images", "annotations", "categories"):
        if not isinstance(doc.get(key), list):
            raise DatasetError(path, key, "missing or not a list")
    return doc


ALLOW_OUTSIDE_ENV = "TOMATOVISION_ALLOW_OUTSIDE"  # set by ``tomatovision --allow-outside``
SPLIT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")  # what dataset export accepts: a word, never a path


def load(path: str | Path, strict: bool = True, check_images: bool = True,
         allow_outside: bool | None = None) -> Dataset:
    """Load and validate a dataset folder (or its annotations.json), or a built card by name (``"tomato-synth-v1"``).

    strict=True raises DatasetError on the first bad input; strict=False skips each bad image or
    annotation and records it in ``Dataset.skipped`` (see ``Dataset.report()``). Image files must lie inside the
    image root (the folder, or ``info.image_root``): absolute names, '..' and symbolic links leading out of it
    are refused unless ``allow_outside`` (default: the environment variable TOMATOVISION_ALLOW_OUTSIDE=1, which
    ``tomatovision --allow-outside`` sets).
    """
    if allow_outside is None:
        allow_outside = os.environ.get(ALLOW_OUTSIDE_ENV, "") == "1"
    path = Path(path)
    if not path.exists() and path.suffix != ".json" and len(path.parts) == 1:  # a card name, not a folder
        from .cards import CARDS_DIR, resolve

        if (CARDS_DIR / f"{path}.yaml").is_file():
            path = resolve(str(path))  # DatasetError naming the build command when it is not built
    ann_path = path if path.suffix == ".json" else path / ANNOTATIONS
    root = ann_path.parent
    doc = read_coco_json(ann_path, "annotations file")
    info = doc.get("info", {})
    if not isinstance(info, dict) or not isinstance(info.get("image_root", ""), str):
        raise DatasetError(ann_path, "info", "must be an object (with a string image_root, if any)")
    image_root = root / info["image_root"] if info.get("image_root") else root  # absolute root wins in '/'
    cat_names = _categories(ann_path, doc["categories"])
    if info.get("masks", True) not in (True, False):
        raise DatasetError(ann_path, "info.masks", f"must be true or false, got {info['masks']!r}")
    box_only = info.get("masks", True) is False
    skipped: list[Skip] = []

    def fail(file, field, msg):
        if strict:
            raise DatasetError(file, field, msg)
        skipped.append(Skip(str(file), field, msg))

    if not doc["images"]:
        raise DatasetError(ann_path, "images", "empty: a dataset needs at least one image")
    images, seen = [], set()
    for k, rec in enumerate(doc["images"]):
        where = f"images[{k}]"
        if not isinstance(rec, dict) or not isinstance(rec.get("id"), int):
            fail(ann_path, f"{where}.id", "missing or not an integer")
            continue
        if rec["id"] in seen:
            raise DatasetError(ann_path, f"{where}.id", f"duplicate image id {rec['id']}")
        seen.add(rec["id"])
        try:
            _check_image(ann_path, where, rec, image_root, check_images, allow_outside)
        except DatasetError as e:
            fail(e.file, e.field, e.message)
            continue
        images.append(rec)
    kept = {r["id"]: r for r in images}

    anns: dict[int, list[dict]] = defaultdict(list)
    ann_ids, fruit_ids = set(), {}
    for k, a in enumerate(doc["annotations"]):
        where = f"annotations[{k}]"
        if not isinstance(a, dict) or not isinstance(a.get("id"), int):
            fail(ann_path, f"{where}.id", "missing or not an integer")
            continue
        where = f"annotations[{k}](id={a['id']})"
        if a["id"] in ann_ids:
            raise DatasetError(ann_path, f"{where}.id", f"duplicate annotation id {a['id']}")
        ann_ids.add(a["id"])
        if not _is_int(a.get("image_id")) or a["image_id"] not in seen:
            fail(ann_path, f"{where}.image_id", f"no image with id {a.get('image_id')!r}")
            continue
        if a["image_id"] not in kept:
            continue  # its image was skipped (and reported) above
        try:
            _check_annotation(ann_path, where, a, kept[a["image_id"]], cat_names, box_only)
        except DatasetError as e:
            fail(e.file, e.field, e.message)
            continue
        if cat_names[a["category_id"]] == "fruit" and a.get("fruit_id") is not None:
            if a["fruit_id"] in fruit_ids:
                raise DatasetError(ann_path, f"{where}.fruit_id", f"duplicate fruit_id {a['fruit_id']}")
            fruit_ids[a["fruit_id"]] = a["image_id"]
        anns[a["image_id"]].append(a)

    for img_id, lst in anns.items():
        keep = []
        for a in lst:
            fid = a.get("fruit_id")
            if cat_names[a["category_id"]] != "fruit" and fid is not None and fruit_ids.get(fid) != img_id:
                fail(ann_path, f"annotations(id={a['id']}).fruit_id",
                     f"dangling fruit_id {fid}: no fruit annotation with it in image {img_id}")
                continue
            keep.append(a)
        anns[img_id] = keep
    return Dataset(root, doc, images, dict(anns), cat_names, skipped, image_root)


def _categories(ann_path: Path, cats: list) -> dict[int, str]:
    out = {}
    for k, c in enumerate(cats):
        if not isinstance(c, dict) or not isinstance(c.get("id"), int) or not isinstance(c.get("name"), str):
            raise DatasetError(ann_path, f"categories[{k}]", "needs an integer id and a string name")
        if c["name"] not in CLASSES:
            raise DatasetError(ann_path, f"categories[{k}].name", f"unknown category {c['name']!r}; known: {CLASSES}")
        if c["id"] in out:
            raise DatasetError(ann_path, f"categories[{k}].id", f"duplicate category id {c['id']}")
        out[c["id"]] = c["name"]
    return out


def _check_confined(ann_path: Path, field: str, name: str, image_root: Path) -> None:
    """A file name must name a file inside the image root: no absolute path, no '..', no link leading out."""
    p = Path(name)
    hint = "pass --allow-outside (tomatovision --allow-outside ...) or load(..., allow_outside=True) to read it"
    if p.is_absolute() or ".." in p.parts or "\\" in name:
        raise DatasetError(ann_path, field, f"{name!r} is not a path inside the dataset folder (absolute or '..'); "
                                            f"{hint}")
    root = os.path.realpath(image_root)
    real = os.path.realpath(image_root / p)
    if os.path.commonpath([root, real]) != root:
        raise DatasetError(ann_path, field, f"{name!r} is a symbolic link leading out of the dataset folder "
                                            f"(to {real}); {hint}")


def _check_image(ann_path: Path, where: str, rec: dict, image_root: Path, check_images: bool,
                 allow_outside: bool = False) -> None:
    for key in ("file_name", "width", "height"):
        if key not in rec:
            raise DatasetError(ann_path, f"{where}.{key}", "missing")
    w, h = rec["width"], rec["height"]
    if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
        raise DatasetError(ann_path, f"{where}.width/height", f"must be positive integers, got {w!r} x {h!r}")
    if "split" in rec and rec["split"] is not None and not (isinstance(rec["split"], str)
                                                             and SPLIT_NAME.fullmatch(rec["split"])):
        raise DatasetError(ann_path, f"{where}.split", f"{rec['split']!r} is not a split name (train, val, test or "
                                                       f"another word of letters, digits, '_' and '-')")
    for key in ("file_name", "depth_file"):
        if key in rec and not (isinstance(rec[key], str) and rec[key]):
            raise DatasetError(ann_path, f"{where}.{key}", f"must be a non-empty string, got {rec[key]!r}")
        if key in rec and any(ord(c) < 32 for c in rec[key]):
            raise DatasetError(ann_path, f"{where}.{key}", f"{rec[key]!r} holds a NUL or control character")
        if key in rec and not allow_outside:
            _check_confined(ann_path, f"{where}.{key}", rec[key], image_root)
    if "depth_file" in rec or "intrinsics" in rec:
        intr = rec.get("intrinsics")
        if not isinstance(intr, dict):
            raise DatasetError(ann_path, f"{where}.intrinsics", "missing or not an object (RGB-D images need it)")
        for f in INTRINSICS_FIELDS:
            v = intr.get(f)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise DatasetError(ann_path, f"{where}.intrinsics.{f}", f"missing or not a finite number: {v!r}")
            if f in ("fx", "fy", "depth_scale", "width", "height") and v <= 0:
                raise DatasetError(ann_path, f"{where}.intrinsics.{f}", f"must be positive, got {v!r}")
        for f, lo, hi in (("fx", 0, 100 * w), ("fy", 0, 100 * h), ("cx", -w, 2 * w), ("cy", -h, 2 * h),
                          ("depth_scale", 0, 1.0)):  # beyond these no real camera; depth_scale: metres per unit
            if not lo < intr[f] <= hi:
                raise DatasetError(ann_path, f"{where}.intrinsics.{f}",
                                   f"{intr[f]!r} is outside the plausible range ({lo:g}, {hi:g}]")
        if (intr["width"], intr["height"]) != (w, h):
            raise DatasetError(ann_path, f"{where}.intrinsics.width/height",
                               f"{intr['width']}x{intr['height']} differs from the image record's {w}x{h}")
    if not check_images:
        return
    _check_png(image_root / rec["file_name"], "file_name", (w, h), depth=False)
    if "depth_file" in rec:
        _check_png(image_root / rec["depth_file"], "depth_file", (w, h), depth=True)


def check_regular_file(path: Path, field: str, what: str = "file") -> None:
    """DatasetError unless ``path`` is a regular file: says 'not found', 'a symbolic link loop', 'a folder' or
    'not a regular file (a FIFO, socket or device)' instead of opening it (a FIFO would block)."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise DatasetError(path, field, f"{what} not found") from None
    except OSError as e:  # ELOOP, ENAMETOOLONG, EACCES...
        raise DatasetError(path, field, f"{what} cannot be read ({e.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise DatasetError(path, field, f"is a folder, not an image {what}")
    if not stat.S_ISREG(st.st_mode):
        raise DatasetError(path, field, f"is not a regular file (a FIFO, socket or device), not an image {what}")


def _check_png(path: Path, field: str, size: tuple[int, int], depth: bool) -> None:
    check_regular_file(path, field)
    try:
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            mode, got = im.mode, im.size
            if im.format != "PNG":  # verify() checks PNG CRCs but not JPEG data: decode it
                im.load()
    except Exception as e:  # PIL raises many types for corrupt files
        raise DatasetError(path, field, f"corrupt or not an image ({type(e).__name__}: {e})") from None
    if got != size:
        raise DatasetError(path, field, f"size {got[0]}x{got[1]} differs from the record's {size[0]}x{size[1]}")
    if depth and mode not in ("I;16", "I;16B", "I;16L"):
        raise DatasetError(path, field, f"depth must be single-channel uint16 PNG, got PIL mode {mode!r}")


def _check_annotation(ann_path: Path, where: str, a: dict, rec: dict, cat_names: dict[int, str],
                      box_only: bool = False) -> None:
    from pycocotools import mask as mask_utils

    if not _is_int(a.get("category_id")) or a["category_id"] not in cat_names:
        raise DatasetError(ann_path, f"{where}.category_id", f"unknown category id {a.get('category_id')!r}")
    if a.get("fruit_id") is not None and not _is_int(a["fruit_id"]):
        raise DatasetError(ann_path, f"{where}.fruit_id", f"must be an integer, got {a['fruit_id']!r}")
    if a.get("score") is not None and not (_is_num(a["score"]) and math.isfinite(a["score"])):
        raise DatasetError(ann_path, f"{where}.score", f"must be a finite number, got {a['score']!r}")
    if "attributes" in a and not isinstance(a["attributes"], dict):
        raise DatasetError(ann_path, f"{where}.attributes", f"must be an object, got {a['attributes']!r}")
    _check_label_fields(ann_path, where, a)
    w, h = rec["width"], rec["height"]
    bbox = a.get("bbox")
    if not (isinstance(bbox, list) and len(bbox) == 4 and all(isinstance(b, (int, float)) for b in bbox)):
        raise DatasetError(ann_path, f"{where}.bbox", f"must be [x, y, w, h], got {bbox!r}")
    x, y, bw, bh = bbox
    if not all(math.isfinite(b) for b in bbox) or bw < 0 or bh < 0:
        raise DatasetError(ann_path, f"{where}.bbox", f"non-finite or negative size: {bbox}")
    tol = 0.5
    if x < -tol or y < -tol or x + bw > w + tol or y + bh > h + tol:
        raise DatasetError(ann_path, f"{where}.bbox", f"{bbox} lies outside the {w}x{h} image")
    seg = a.get("segmentation")
    if isinstance(seg, dict):
        if seg.get("size") != [h, w]:
            raise DatasetError(ann_path, f"{where}.segmentation.size", f"{seg.get('size')} is not the image's [{h}, {w}]")
        rle = dict(seg)
        if isinstance(rle.get("counts"), list):
            if not all(_is_int(c) and c >= 0 for c in rle["counts"]) or sum(rle["counts"]) != h * w:
                raise DatasetError(ann_path, f"{where}.segmentation.counts",
                                   f"run lengths must be >= 0 and sum to {h * w}")
            rle = mask_utils.frPyObjects(rle, h, w)
        elif isinstance(rle.get("counts"), str):
            try:
                check_rle(rle, h, w)
            except ValueError as e:
                raise DatasetError(ann_path, f"{where}.segmentation.counts", f"malformed RLE string: {e}") from None
            rle = coco_rle(rle)
        else:
            raise DatasetError(ann_path, f"{where}.segmentation.counts", "must be an RLE string or list")
    elif isinstance(seg, list) and seg:
        for poly in seg:
            ok = (isinstance(poly, list) and len(poly) >= 6 and len(poly) % 2 == 0
                  and all(_is_num(x) and math.isfinite(x) for x in poly))
            pts = np.asarray(poly, dtype=float).reshape(-1, 2) if ok else None
            if pts is None:
                raise DatasetError(ann_path, f"{where}.segmentation", "polygon needs an even count of >= 6 numbers")
            if (pts < -tol).any() or (pts[:, 0] > w + tol).any() or (pts[:, 1] > h + tol).any():
                raise DatasetError(ann_path, f"{where}.segmentation", f"polygon lies outside the {w}x{h} image")
        rle = mask_utils.merge(mask_utils.frPyObjects(seg, h, w))
    elif seg is None and "segmentation" not in a and box_only:  # a box-only dataset (info.masks false)
        rle = mask_utils.frPyObjects(np.array([[x, y, bw, bh]], np.float64), h, w)[0]
        a["_mask_from_box"] = True
    else:
        raise DatasetError(ann_path, f"{where}.segmentation", "missing (RLE dict or polygon list needed; a "
                                                              "box-only dataset says so with info.masks false)")
    rle = stored_rle(rle)
    a["_rle"] = rle
    if "area" not in a:  # COCO's area ranges (small / medium / large) read it: the mask's, never the box's
        a["area"] = int(mask_utils.area(coco_rle(rle)))
    elif not (_is_num(a["area"]) and math.isfinite(a["area"]) and a["area"] >= 0):
        raise DatasetError(ann_path, f"{where}.area", f"must be a finite number >= 0, got {a['area']!r}")
    if "fruit_3d" in a:
        raw = a["fruit_3d"]
        if not isinstance(raw, dict):
            raise DatasetError(ann_path, f"{where}.fruit_3d", f"must be an object, got {type(raw).__name__}")
        for key in ("center", "semi_axes", "growth_axis"):  # before from_dict, which would read "123" as 1, 2, 3
            v = raw.get(key)
            if not (isinstance(v, list) and len(v) == 3 and all(_is_num(x) and math.isfinite(x) for x in v)):
                raise DatasetError(ann_path, f"{where}.fruit_3d.{key}", f"must be a list of 3 finite numbers, got {v!r}")
        try:
            lab = FruitLabel.from_dict(a["fruit_3d"])
        except (KeyError, TypeError, ValueError) as e:
            raise DatasetError(ann_path, f"{where}.fruit_3d", f"invalid 3D label: {e}") from None
        for key in ("center", "semi_axes", "growth_axis"):
            if len(getattr(lab, key)) != 3 or not all(math.isfinite(x) for x in getattr(lab, key)):
                raise DatasetError(ann_path, f"{where}.fruit_3d.{key}", "must be 3 finite numbers")
        if min(lab.semi_axes) <= 0:
            raise DatasetError(ann_path, f"{where}.fruit_3d.semi_axes", f"must be positive, got {list(lab.semi_axes)}")
        for key in ("phi_deg", "theta_deg", "visible_fraction", "distance_m", "radius_m", "peduncle_angle_deg"):
            v = getattr(lab, key)
            if not (_is_num(v) and math.isfinite(v)):
                raise DatasetError(ann_path, f"{where}.fruit_3d.{key}", f"must be a finite number, got {v!r}")
        if lab.fruit_id != a.get("fruit_id"):
            raise DatasetError(ann_path, f"{where}.fruit_3d.fruit_id",
                               f"{lab.fruit_id!r} differs from the annotation's fruit_id {a.get('fruit_id')!r}")


# where a fruit annotation came from (the review page, docs/review.md); absent: the dataset's own label
LABEL_SOURCES = ("human", "prediction", "prediction-corrected")


def _check_label_fields(ann_path: Path, where: str, a: dict) -> None:
    """``label_source`` (a known string), ``prediction`` and ``estimated_3d`` (objects; the estimators' output,
    never read as the geometry label ``fruit_3d``) of an annotation accepted from a prediction."""
    if "label_source" in a and a["label_source"] not in LABEL_SOURCES:
        raise DatasetError(ann_path, f"{where}.label_source", f"must be one of {list(LABEL_SOURCES)}, "
                           f"got {a['label_source']!r}")
    for key in ("prediction", "estimated_3d", "human_label"):
        if key in a and not isinstance(a[key], dict):
            raise DatasetError(ann_path, f"{where}.{key}", f"must be an object, got {a[key]!r}")
    est = a.get("estimated_3d")
    if est is not None and est.get("label_source", "estimated") != "estimated":
        raise DatasetError(ann_path, f"{where}.estimated_3d.label_source",
                           f"must be 'estimated', got {est.get('label_source')!r}")


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)
