"""Shipped checkpoints (``weights/manifest.json``): look-up, sha256 and class-list checks, save / load.

A manifest entry: ``name``, ``model`` (registry name), ``file`` (relative to ``weights/``), ``architecture``,
``classes``, ``input_size``, ``dataset`` (``card``, ``split``), ``command`` (how it was trained), ``sha256``,
``metrics`` (what it reached), ``default`` (the one ``models.get(model)`` loads).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from ..engine.options import DEFAULT_SCORE_THRESHOLD
from ..paths import checkout, resource
from ..paths import file_sha256 as sha256  # noqa: F401  (W.sha256: the file digest)
from .base import ModelError

CHECKPOINT_FORMAT = "tomatovision-checkpoint/1"
REQUIRED = ("name", "model", "file", "architecture", "classes", "input_size", "dataset", "command", "sha256",
            "metrics")


class WeightsError(ModelError):
    """A checkpoint is missing, corrupt, differs from its manifest sha256, or has other classes."""


def weights_dir() -> Path:
    """$TOMATOVISION_WEIGHTS, else the checkout's weights/ or the installed wheel's copy of it."""
    return Path(os.environ.get("TOMATOVISION_WEIGHTS") or resource("weights"))


def restore_hint() -> str:
    """How to get the shipped checkpoints back: retrain them in a checkout, else reinstall or point elsewhere."""
    if checkout() is not None:
        return "run 'make weights' to retrain it"
    return ("reinstall tomatovision (its wheel ships the checkpoints), or set TOMATOVISION_WEIGHTS to a folder "
            "with manifest.json and the .pt files (a checkout's weights/)")


def writable_dir() -> Path:
    """Where ``models publish`` may write: $TOMATOVISION_WEIGHTS or the checkout's weights/, never the installed
    package's copy (WeightsError saying what to do)."""
    if os.environ.get("TOMATOVISION_WEIGHTS") or checkout() is not None:
        return weights_dir()
    raise WeightsError(f"{weights_dir()}: the installed package's weights are read-only; copy the folder "
                       f"(cp -r {weights_dir()} DIR) and set TOMATOVISION_WEIGHTS=DIR to publish into it")


def manifest_path(root: Path | None = None) -> Path:
    return (root or weights_dir()) / "manifest.json"


def read_manifest(root: Path | None = None) -> list[dict]:
    """The manifest's entries ([] when there is no manifest); WeightsError naming the field when malformed."""
    p = manifest_path(root)
    if not p.is_file():
        return []
    try:
        doc = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise WeightsError(f"{p}: not valid JSON: {e}") from None
    entries = doc.get("weights") if isinstance(doc, dict) else None
    if not isinstance(entries, list):
        raise WeightsError(f"{p}: weights: missing or not a list")
    for k, e in enumerate(entries):
        missing = [f for f in REQUIRED if not isinstance(e, dict) or f not in e]
        if missing:
            raise WeightsError(f"{p}: weights[{k}]: missing {missing}")
    return entries


def write_entry(entry: dict, root: Path | None = None) -> Path:
    """Add or replace (by name) one manifest entry; a new default unsets the model's other defaults."""
    missing = [f for f in REQUIRED if f not in entry]
    if missing:
        raise WeightsError(f"manifest entry {entry.get('name')!r}: missing {missing}")
    entries = [e for e in read_manifest(root) if e["name"] != entry["name"]]
    if entry.get("default"):
        for e in entries:
            if e["model"] == entry["model"]:
                e["default"] = False
    entries.append(entry)
    entries.sort(key=lambda e: (e["model"], e["name"]))
    p = manifest_path(root)
    p.parent.mkdir(parents=True, exist_ok=True)
    _write_manifest(p, entries)
    return p


def _write_manifest(p: Path, entries: list[dict]) -> None:
    from ..outputs import write_atomic

    write_atomic(p, (json.dumps({"weights": entries}, indent=2) + "\n").encode())


def remove_entry(name: str, root: Path | None = None) -> bool:
    """Drop the entry ``name`` from the manifest; False when there was none."""
    entries = read_manifest(root)
    kept = [e for e in entries if e["name"] != name]
    if len(kept) == len(entries):
        return False
    _write_manifest(manifest_path(root), kept)
    return True


def entries_for(model: str, root: Path | None = None) -> list[dict]:
    return [e for e in read_manifest(root) if e["model"] == model]


def default_entry(model: str, root: Path | None = None) -> dict | None:
    """The manifest entry ``models.get(model)`` loads by default (the one marked default, else the only one)."""
    es = entries_for(model, root)
    marked = [e for e in es if e.get("default")]
    if marked:
        return marked[0]
    return es[0] if len(es) == 1 else None


def resolve(model: str, weights: str | Path | None, root: Path | None = None) -> tuple[Path | None, dict | None]:
    """(checkpoint path, manifest entry or None) for ``weights``: None -> the model's default shipped entry,
    a manifest name -> that entry, a path -> that file (with its entry when the manifest lists the same file)."""
    root = root or weights_dir()
    if weights is None:
        e = default_entry(model, root)
        return (None, None) if e is None else (root / e["file"], e)
    by_name = {e["name"]: e for e in read_manifest(root)}
    if str(weights) in by_name:
        e = by_name[str(weights)]
        if e["model"] != model:
            raise WeightsError(f"weights {weights!r} are for model {e['model']!r}, not {model!r}")
        return root / e["file"], e
    p = Path(weights)
    if not p.is_file():
        raise WeightsError(f"{p}: weights file not found (and no manifest entry named {str(weights)!r}; "
                           f"known: {sorted(by_name)})")
    digest = sha256(p)
    for e in by_name.values():  # the same file, or a copy of it anywhere: the entry's checks apply
        if (root / e["file"]).resolve() == p.resolve() or (e["model"] == model and e["sha256"] == digest):
            return p, e
    return p, None


def operating_threshold(path: Path | None, entry: dict | None, meta: dict, given: float | None) -> tuple[float, str]:
    """(score threshold, where it came from): the caller's, the manifest entry's, the checkpoint's, or 0.5 with
    a warning (a file matching no manifest entry has no tuned operating point)."""
    if given is not None:
        return float(given), "given"
    if entry is not None and "score_threshold" in entry:
        return float(entry["score_threshold"]), f"manifest entry {entry['name']!r}"
    if "score_threshold" in meta:
        return float(meta["score_threshold"]), "checkpoint metadata"
    if path is not None:
        import warnings

        warnings.warn(f"{path} (sha256 {sha256(path)[:12]}) matches no manifest entry and records no operating "
                      f"threshold: using the default score threshold {DEFAULT_SCORE_THRESHOLD:g} "
                      f"(pass --score-threshold / score_threshold)", stacklevel=3)
    return DEFAULT_SCORE_THRESHOLD, "default"


def verify(path: Path, entry: dict | None) -> None:
    """Refuse a missing file or one whose sha256 differs from its manifest entry."""
    if not Path(path).is_file():
        raise WeightsError(f"{path}: weights file not found" + (f"; {restore_hint()}" if entry else ""))
    if entry is not None:
        got = sha256(path)
        if got != entry["sha256"]:
            raise WeightsError(f"{path}: sha256 {got} differs from the manifest's {entry['sha256']} "
                               f"(entry {entry['name']!r}): the file is corrupt or was replaced; "
                               f"{restore_hint()}")


def check_classes(path: Path, got, expected) -> None:
    """Refuse a checkpoint whose class list differs from the expected one."""
    if list(got) != list(expected):
        raise WeightsError(f"{path}: checkpoint classes {list(got)} differ from the expected {list(expected)}")


def check_integrity(path: Path) -> None:
    """A torch checkpoint is a zip: every member's CRC-32 must match (a flipped bit in a tensor would
    otherwise load as a silently different network). WeightsError naming the member; legacy non-zip files
    are left to ``torch.load``."""
    import zipfile

    if not zipfile.is_zipfile(path):
        return
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise WeightsError(f"{path}: corrupt checkpoint (its zip structure cannot be read: {e})") from None
    if bad is not None:
        raise WeightsError(f"{path}: corrupt checkpoint: the CRC-32 of its member {bad!r} does not match (the "
                           f"file was damaged after it was written); re-download or retrain it")


def checkpoint_kind(path: Path) -> str | None:
    """What a checkpoint that is not a plain state dict holds, from its pickle's module names:
    'ultralytics (yolo-seg)' or None."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            pkl = next((n for n in z.namelist() if n.endswith("data.pkl")), None)
            raw = z.read(pkl) if pkl else b""
    except (zipfile.BadZipFile, OSError):
        return None
    if b"ultralytics" in raw:
        return "an ultralytics YOLO checkpoint (model yolo-seg)"
    return None


def load_torch(path: Path):
    """``torch.load`` on the CPU with ``weights_only`` after the zip CRC check; WeightsError for a corrupt
    file, or one of another kind (named: e.g. an ultralytics checkpoint given to faster-rcnn)."""
    import torch

    check_integrity(path)
    if Path(path).is_file() and Path(path).stat().st_size == 0:
        raise WeightsError(f"{path}: cannot read the checkpoint: the file is empty")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises RuntimeError / UnpicklingError / EOFError / zipfile errors
        kind = checkpoint_kind(path)
        if kind is not None:
            raise WeightsError(f"{path}: this is {kind}, not a state dict or tomatovision checkpoint of this "
                               f"model: give it to that model") from None
        raise WeightsError(f"{path}: cannot read the checkpoint (corrupt or not a torch file): "
                           f"{type(e).__name__}: {(str(e).splitlines() or ['empty or truncated file'])[0][:200]}") from None


def save_checkpoint(path: Path, state_dict: dict, meta: dict, half: bool = True) -> Path:
    """Save ``{format, **meta, state_dict}`` (floating tensors as fp16 when ``half``) to ``path``."""
    import torch

    sd = {k: (v.detach().cpu().half() if half and v.is_floating_point() else v.detach().cpu())
          for k, v in state_dict.items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": CHECKPOINT_FORMAT, **meta, "state_dict": sd}, path)
    return path
