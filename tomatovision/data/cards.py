"""Dataset cards (``datasets/*.yaml``): a generator recipe, its seed and splits, and the reference fingerprint
(``datasets/<name>.fingerprint.json.gz``, tomatovision.data.fingerprint) a build is verified against. Reading
only: building a card is tomatovision.synth.cards.build_card (data never imports synth)."""
from __future__ import annotations

import difflib
import os
from pathlib import Path

import yaml

from ..paths import cache_root, is_plain_name, resource
from .errors import DatasetError
from .schema import ANNOTATIONS

CARDS_DIR = resource("datasets")  # the checkout's datasets/, or the installed wheel's copy


def cache_dir() -> Path:
    """Where built datasets live: $TOMATOVISION_CACHE, else <checkout>/.cache/datasets (git-ignored) or, for an
    installed wheel, ~/.cache/tomatovision/datasets (tomatovision.paths.cache_root)."""
    return Path(os.environ.get("TOMATOVISION_CACHE") or cache_root() / "datasets")


def card_path(name: str) -> Path:
    """The card yaml of a card name (or a .yaml path); DatasetError saying what is wrong otherwise: a path
    (a '/', a '.json' / '.yaml' name, or one that exists) that is not a dataset is said to be so, with a
    close folder name; a card name that is not one gets the closest card or folder name."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    known = sorted(q.stem for q in CARDS_DIR.glob("*.yaml"))
    s = str(name)
    if "/" in s or "\\" in s or s.startswith(".") or p.suffix.lower() in (".yaml", ".yml", ".json") or p.exists():
        problem, hint = _path_problem(p)
        raise DatasetError(p, "<path>", f"{problem}; give a dataset folder with annotations.json or a card name "
                                        f"(known: {known}){hint}")
    card = CARDS_DIR / f"{name}.yaml"
    if not card.is_file():
        hint = _close(s, known, "the card ") or _close(s, _folders(Path(".")), "the folder ./")
        raise DatasetError(card, "<card>", f"no dataset card named {name!r} and no folder {name!r} here; known "
                                           f"cards: {known}{hint}")
    return card


def _close(name: str, options: list[str], what: str) -> str:
    """'; did you mean <what><option>?' for the closest of ``options`` (difflib), else ''."""
    m = difflib.get_close_matches(name, options, n=1, cutoff=0.6)
    return f"; did you mean {what}{m[0]}?" if m else ""


def _folders(parent: Path, limit: int = 2000) -> list[str]:
    try:
        return [d.name for _, d in zip(range(limit), parent.iterdir()) if d.is_dir()]
    except OSError:
        return []


def _path_problem(p: Path) -> tuple[str, str]:
    """What is wrong with a path given as a dataset: missing (with the first missing folder and a close name),
    a file (annotations.json itself, another JSON file), or a folder without annotations.json; and a hint."""
    if not p.exists():
        missing = p
        while not missing.parent.exists() and missing.parent != missing:
            missing = missing.parent
        where = "" if missing == p else f" ({missing} does not exist)"
        hint = _close(missing.name, _folders(missing.parent), str(missing.parent) + "/") if missing.name else ""
        return f"no such folder: {p}{where}: it is not a dataset folder nor a card", hint
    if p.is_dir():
        return "is not a dataset folder (it exists, but holds no annotations.json) nor a card (.yaml)", ""
    if p.name == ANNOTATIONS:
        return "is a file: it is not a dataset folder", f"; give the folder that holds it: {p.parent}"
    if p.suffix.lower() == ".json":
        return ("is a JSON file: it is not a dataset folder (a folder with annotations.json)",
                f"; a plain COCO file is imported with 'tomatovision dataset import coco --json {p} --images DIR "
                f"--out DIR'")
    return "is a file: it is not a dataset folder nor a card (.yaml)", ""


def read_card(name: str) -> dict:
    p = card_path(name)
    try:
        card = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise DatasetError(p, "<yaml>", f"not valid YAML: {e}") from None
    if not isinstance(card, dict):
        raise DatasetError(p, "<yaml>", "a card must be a mapping (name, generator, seed, frames, splits)")
    required = ("name", "source") if "source" in card else ("name", "generator", "seed", "frames", "splits")
    for key in required:  # a generated card, or real photos (``source:``, data/real_cards.py)
        if key not in card:
            raise DatasetError(p, key, "missing")
    if "source" in card and not (isinstance(card["source"], dict) and isinstance(card["source"].get("folder"), str)):
        raise DatasetError(p, "source", "must be a mapping with folder (and url, licence)")
    for key in ("fingerprint", "split_file", "test_copy"):  # files of the card: they stay in its folder
        v = card.get(key)
        if v is not None and not is_plain_name(v):
            raise DatasetError(p, key, f"{v!r} must be a plain file name in the cards folder {p.parent}")
    if not is_plain_name(card["name"]):
        raise DatasetError(p, "name", f"{card['name']!r} is not a dataset name (it names the cache folder)")
    card["_path"] = str(p)
    return card


def built_path(name: str) -> Path:
    return cache_dir() / read_card(name)["name"]


def resolve(arg: str | Path) -> Path:
    """A dataset folder given as a path, or a card name / card yaml (must be built)."""
    p = Path(arg)
    if p.is_dir():
        if not (p / ANNOTATIONS).is_file():
            raise DatasetError(p / ANNOTATIONS, "<file>", "dataset folder has no annotations.json")
        return p
    out = built_path(str(arg))
    if not (out / ANNOTATIONS).is_file():
        raise DatasetError(out / ANNOTATIONS, "<file>",
                           f"dataset {arg!r} is not built; run 'tomatovision dataset build {arg}'")
    return out


def fingerprint_path(name: str) -> Path:
    """The card's reference fingerprint file (``fingerprint:`` in the card, default <name>.fingerprint.json.gz)."""
    card = read_card(name)
    return Path(card["_path"]).parent / card.get("fingerprint", f"{card['name']}.fingerprint.json.gz")


def card_protocol(card: dict) -> dict:
    """The card's approach-label protocol (``labels: {ee_radius_m, sweep_length_m}``), validated."""
    from ..sweep import protocol

    labels = card.get("labels") or {}
    unknown = set(labels) - {"ee_radius_m", "sweep_length_m"} if isinstance(labels, dict) else None
    if unknown is None or unknown:
        raise DatasetError(Path(card["_path"]), "labels",
                           f"expected a mapping with ee_radius_m / sweep_length_m, got {labels!r}")
    try:
        return protocol(**labels)
    except (TypeError, ValueError) as e:
        raise DatasetError(Path(card["_path"]), "labels", str(e)) from None

