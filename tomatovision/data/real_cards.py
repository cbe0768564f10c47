"""Cards of real labelled photos (``source:`` instead of ``generator:``), e.g. ``tomato-real-v1``.

A real card names where the photos come from (a folder relative to the checkout, the public download), the
committed split file (``<name>.split.json``: per photo its file, sha256, near-duplicate group and split, made
by ``make_split``) and an in-repository copy of the test split (``test_copy``), so that a fresh clone without
the source folder still scores every model on the real test photos. ``build_real_card`` imports the source
folder with the split file's splits (every file's sha256 checked), else the test copy alone.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from ..paths import checkout, file_sha256 as _sha256
from .errors import DatasetError
from .schema import ANNOTATIONS

SPLIT_FORMAT = "tomatovision-split/1"


def source_folder(card: dict) -> Path:
    """The card's source folder: relative to the checkout (to the current folder for an installed wheel)."""
    p = Path(card["source"]["folder"])
    return p if p.is_absolute() else (checkout() or Path.cwd()) / p


def split_file(card: dict) -> Path:
    return Path(card["_path"]).parent / card.get("split_file", f"{card['name']}.split.json")


def test_copy(card: dict) -> Path:
    return Path(card["_path"]).parent / card.get("test_copy", f"{card['name']}-test")


def read_split(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(path, "<json>", f"cannot read the split file: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != SPLIT_FORMAT or not isinstance(doc.get("images"), list):
        raise DatasetError(path, "format", f"not a {SPLIT_FORMAT} split file")
    for k, r in enumerate(doc["images"]):
        if not (isinstance(r, dict) and isinstance(r.get("stem"), str) and r.get("split") in ("train", "val", "test")
                and isinstance(r.get("sha256"), str) and isinstance(r.get("group"), int)):
            raise DatasetError(path, f"images[{k}]", "needs stem, file, sha256, group and a split name")
    return doc


def make_split(voc_root: Path, source_split: dict[str, str]) -> dict:
    """The de-duplicated split of a VOC folder: near-duplicate groups (``dedup.groups``: perceptual hash or
    ImageNet-feature cosine), each group in the split most of its photos had in ``source_split``."""
    from . import dedup

    files = sorted((voc_root / "JPEGImages").iterdir(), key=lambda p: (len(p.stem), p.stem))
    files = [f for f in files if f.suffix.lower() in (".jpg", ".jpeg", ".png")]
    hashes = [dedup.phash(f) for f in files]
    feats = dedup.embed(files)
    grp = dedup.groups(hashes, features=feats)
    preferred = [source_split.get(f.stem, "train") for f in files]
    final = dedup.group_split(grp, preferred)
    sizes: dict[int, int] = {}
    for g in grp:
        sizes[g] = sizes.get(g, 0) + 1
    moved = sum(a != b for a, b in zip(preferred, final))
    return {"format": SPLIT_FORMAT, "source": str(voc_root.name),
            "method": {"phash_max_distance": dedup.DEFAULT_MAX_DISTANCE, "min_cosine": dedup.DEFAULT_MIN_COSINE,
                       "features": "efficientnet-lite0 ImageNet, global average pool, 224 x 224"},
            "summary": {"images": len(files), "groups": len(sizes),
                        "groups_of_two_or_more": sum(v > 1 for v in sizes.values()),
                        "photos_in_such_groups": sum(v for v in sizes.values() if v > 1),
                        "largest_group": max(sizes.values()), "moved_from_source_split": moved,
                        "splits": {s: final.count(s) for s in ("train", "val", "test")}},
            "images": [{"stem": f.stem, "file": f.name, "sha256": _sha256(f), "phash": f"{h:016x}", "group": g,
                        "source_split": p, "split": s}
                       for f, h, g, p, s in zip(files, hashes, grp, preferred, final)]}


def build_real_card(card: dict, out: Path, progress: bool = True) -> str:
    """Import the card's photos into ``out`` (atomically); returns what was built ('full' or 'test copy')."""
    from ..outputs import atomic_dir
    from .voc import import_voc

    sf = split_file(card)
    split = read_split(sf)
    src = source_folder(card)
    info = {"card": card["name"], "licence": card["source"].get("licence"), "url": card["source"].get("url")}
    if (src / "Annotations").is_dir():
        for k, r in enumerate(split["images"]):
            f = src / "JPEGImages" / r["file"]
            if not f.is_file():
                raise DatasetError(f, "file", f"listed in {sf.name} but missing from {src}")
            if _sha256(f) != r["sha256"]:
                raise DatasetError(f, "sha256", f"differs from {sf.name}'s: not the card's version of the photo")
        splits = {r["stem"]: r["split"] for r in split["images"]}
        with atomic_dir(out, overwrite=True) as tmp:
            import_voc(src, tmp, splits=splits, source={"card": card["name"]})
            _add_info(tmp / ANNOTATIONS, info | {"built_from": "source folder"})
        return "full"
    copy = test_copy(card)
    if not (copy / ANNOTATIONS).is_file():
        raise DatasetError(src, "source.folder", f"not found, and no test copy at {copy}: download the set from "
                                                 f"{card['source'].get('url')} into {src}")
    with atomic_dir(out, overwrite=True) as tmp:
        doc = json.loads((copy / ANNOTATIONS).read_text())
        doc["info"]["image_root"] = str(copy.resolve())
        (tmp / ANNOTATIONS).write_text(json.dumps(doc, separators=(",", ":")))
        _add_info(tmp / ANNOTATIONS, info | {"built_from": "test copy (train / val absent: download the set "
                                                           f"from {card['source'].get('url')} into {src})"})
    return "test copy"


def _add_info(path: Path, extra: dict) -> None:
    doc = json.loads(path.read_text())
    doc["info"].update(extra)
    path.write_text(json.dumps(doc, separators=(",", ":")))


def write_test_copy(card: dict, built: Path) -> Path:
    """Copy the test split's photos and annotations of a full build into the card's ``test_copy`` folder
    (committed; the images keep their bytes)."""
    from .loader import load

    ds = load(built).split("test")
    dst = test_copy(card)
    if dst.exists():
        shutil.rmtree(dst)
    (dst / "images").mkdir(parents=True)
    keep = {r["id"] for r in ds.images}
    images = []
    for r in ds.images:
        shutil.copyfile(ds.image_root / r["file_name"], dst / "images" / r["file_name"])
        images.append({**r, "file_name": f"images/{r['file_name']}"})
    doc = dict(ds.doc)
    doc["images"] = images
    doc["annotations"] = [a for a in doc["annotations"] if a["image_id"] in keep]
    doc["annotations"] = [{k: v for k, v in a.items() if not k.startswith("_")} for a in doc["annotations"]]
    doc["categories"] = ds.doc["categories"]
    doc["info"] = {k: v for k, v in doc["info"].items() if k not in ("image_root", "built_from")}
    doc["info"]["source"] = {k: v for k, v in doc["info"]["source"].items() if k != "folder"}
    (dst / ANNOTATIONS).write_text(json.dumps(doc, indent=0, separators=(",", ":")))
    return dst
