"""Training loops for the learned models (``tomatovision train yolo-seg|faster-rcnn``)."""
from __future__ import annotations

import json
from pathlib import Path


def resolve_device(device: str | None = None) -> str:
    """``device`` or, when None, ``cuda`` where a GPU is present and ``cpu`` otherwise."""
    if device:
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def append_log(path: Path, record: dict) -> None:
    """Append one json line to a training log."""
    with open(path, "a") as f:
        f.write(json.dumps(record) + "\n")
