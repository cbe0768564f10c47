"""Training loops for the learned models (``tomatovision train yolo-seg|faster-rcnn``)."""
from __future__ import annotations

import json
from pathlib import Path

PACK_SUFFIX = ".tvpack"  # training packs (training/pack.py): a split's inputs and targets in one file


def resolve_device(device: str | None = None) -> str:
    """``device`` or, when None, ``cuda`` where a GPU is present and ``cpu`` otherwise."""
    if device:
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def annotations_sha256(paths):
    """sha256 of each dataset folder's annotations.json (a training pack: of the file itself); one string for
    one dataset, a list for several (what a checkpoint and its manifest entry record)."""
    from ..models.weights import sha256

    out = [sha256(p if p.suffix == PACK_SUFFIX else p / "annotations.json") for p in map(Path, paths)]
    return out[0] if len(out) == 1 else out


def append_log(path: Path, record: dict) -> None:
    """Append one json line to a training log."""
    with open(path, "a") as f:
        f.write(json.dumps(record) + "\n")
