"""Train ``yolo-seg`` (ultralytics YOLOv8-seg, from scratch, offline) on a tomatovision dataset.

The dataset's train / val splits are exported to the ultralytics layout (``<out>/dataset``, symlinked
images) with classes fruit / peduncle / main_stem; ultralytics trains in ``<out>/run`` (its own progress
bar, ``last.pt`` every epoch, so ``resume=True`` goes on from ``<out>/run/weights/last.pt``); the best
checkpoint is copied to ``<out>/model.pt``. AMP is off (its check would download a model) and no pretrained
weights are used.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from ..data import load
from ..data.cards import resolve
from ..models.base import ModelError
from ..models.yolo_seg import CLASSES, SIZES, require_ultralytics
from . import resolve_device

FINAL = "model.pt"
TRAIN_META = "train_meta.json"  # what publish records: data, split, initial weights, command


def export(data, out: Path, val_data=None) -> Path:
    """Export the train split of ``data`` and the val split of ``val_data`` (default ``data``) for
    ultralytics; returns the ``data.yaml`` path."""
    import yaml

    from ..data.yolo import DATA_YAML, export_yolo_seg

    if val_data is None or str(val_data) == str(data):
        export_yolo_seg(load(resolve(data)), out, classes=CLASSES, splits=["train", "val"], link=True,
                        overwrite=True)
        return out / DATA_YAML
    import shutil

    export_yolo_seg(load(resolve(data)), out, classes=CLASSES, splits=["train"], link=True, overwrite=True)
    val_dir = out.with_name(f".{out.name}.val")  # each export replaces its folder whole: val goes beside, then in
    export_yolo_seg(load(resolve(val_data)), val_dir, classes=CLASSES, splits=["val"], link=True, overwrite=True)
    for sub in ("images", "labels"):
        shutil.move(str(val_dir / sub / "val"), str(out / sub / "val"))
    shutil.rmtree(val_dir)
    spec = {"path": str(out.resolve()), "train": "images/train", "val": "images/val",
            "names": dict(enumerate(CLASSES))}
    (out / DATA_YAML).write_text(yaml.safe_dump(spec, sort_keys=False))
    return out / DATA_YAML


def train(data, out, epochs: int = 50, imgsz: int = 416, batch: int = 8, size: str = "n",
          device: str | None = None, resume: bool = False, seed: int = 0, workers: int = 0, threads: int | None = 2,
          progress: bool = True, command: str = "", fraction: float = 1.0, val_data=None,
          weights: str | Path | None = None, warmup_epochs: float = 3.0) -> Path:
    """Train and return ``<out>/model.pt`` (ultralytics checkpoint whose ``names`` are fruit/peduncle/main_stem).

    ``val_data``: the dataset whose val split ultralytics validates on (default ``data``); ``weights``: an
    ultralytics checkpoint to start from (fine-tuning; default: scratch); ``warmup_epochs``: ultralytics'
    learning-rate warm-up (its default 3; a short fine-tune wants less)."""
    require_ultralytics()
    import torch
    from ultralytics import YOLO

    if size not in SIZES:
        raise ModelError(f"unknown YOLOv8 size {size!r}; known: {SIZES}")
    if threads:
        torch.set_num_threads(threads)
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    dev = resolve_device(device)
    last = out / "run" / "weights" / "last.pt"
    if resume and last.is_file():
        YOLO(str(last)).train(resume=True)
    else:
        data_yaml = export(data, out / "dataset", val_data)
        if weights is not None and not Path(weights).is_file():
            raise ModelError(f"{weights}: initial yolo-seg checkpoint not found")
        y = YOLO(str(weights) if weights else f"yolov8{size}-seg.yaml", task="segment")
        y.train(data=str(data_yaml), epochs=epochs, imgsz=imgsz, batch=batch, device="cpu" if dev == "cpu" else 0,
                project=str(out), name="run", exist_ok=True,
                pretrained=weights is not None,  # False would re-initialise a loaded checkpoint
                amp=False, plots=False,
                workers=workers, seed=seed, deterministic=True, verbose=progress, fraction=fraction,
                val=True, save_period=-1, warmup_epochs=warmup_epochs)
    best = out / "run" / "weights" / "best.pt"
    src = best if best.is_file() else last
    if not src.is_file():
        raise ModelError(f"ultralytics wrote no checkpoint under {out / 'run' / 'weights'}")
    (out / "command.txt").write_text(command + "\n")
    if not (resume and last.is_file()):  # a resumed run keeps the record of the run it goes on
        (out / TRAIN_META).write_text(json.dumps({"dataset": str(data), "split": "train",
                                                  "val_data": str(val_data or data),
                                                  "init_weights": None if weights is None else str(weights),
                                                  "command": command}, indent=1))
    shutil.copyfile(src, out / FINAL)
    return out / FINAL
