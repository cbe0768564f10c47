"""``tomatovision train yolo-seg|faster-rcnn|mask-rcnn|stem-seg --data DIR|CARD --epochs E --imgsz S --out DIR [--resume]``."""
from __future__ import annotations

import shlex
import click

from ..data import DatasetError
from ..models.base import ModelError


def _command() -> str:
    """The invoked command with every option spelled out (recorded in the checkpoint and the manifest)."""
    ctx = click.get_current_context()
    parts = ["tomatovision", "train", ctx.info_name]
    for p in ctx.command.params:
        v = ctx.params.get(p.name)
        if isinstance(p, click.Option) and p.is_flag:
            if v:
                parts.append(p.opts[0])
        elif v is not None:
            v = ",".join(map(str, v)) if isinstance(v, (tuple, list)) else v  # --scales 384,448: as typed
            parts += [p.opts[0], shlex.quote(str(v))]
    return " ".join(parts)


RUN_FILES = ("model.pt", "last.pt", "run")  # what a training run leaves in --out (run/: ultralytics')


def check_run_dir(out, resume: bool, overwrite: bool) -> None:
    """Before any work: ``--out`` must be writable, and an earlier run in it is kept unless ``--resume``
    (go on from it) or ``--overwrite`` (a fresh run replaces its files)."""
    from pathlib import Path

    from ..outputs import OutputError, check_out_dir

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise click.UsageError(f"--out {out} is a file, not a folder")
    found = [f for f in RUN_FILES if (out / f).exists()] if out.is_dir() else []
    if found and not (resume or overwrite):
        raise click.UsageError(f"--out {out} holds an earlier run ({', '.join(found)}): pass --resume to go on "
                               f"from it or --overwrite to replace it with a fresh run")
    try:  # a file on the way, a folder that cannot be written: said before any work, nothing made
        check_out_dir(out, overwrite=True)
    except OutputError as e:
        raise click.UsageError(f"--out {out} cannot be written ({e}); nothing was trained") from None


def _run(fn, overwrite: bool = False, **kw):
    check_run_dir(kw["out"], kw.get("resume", False), overwrite)
    try:
        path = fn(**kw)
    except (DatasetError, ModelError, FloatingPointError, ValueError) as e:
        raise click.ClickException(str(e)) from None
    click.echo(f"wrote {path}")


@click.group()
def train() -> None:
    """Train a model (CPU by default, the GPU where present; resumable with --resume)."""


def _int_list(ctx, param, value):
    if value is None:
        return None
    try:
        out = tuple(int(x) for x in str(value).split(","))
    except ValueError:
        raise click.BadParameter(f"{value!r}: give integers separated by commas, e.g. 384,448,512") from None
    if not out or min(out) < 64:
        raise click.BadParameter(f"{value!r}: every size must be >= 64")
    return out


def _detector_options(archs: list[str], arch_help: str):
    """The options of the torchvision detectors' training commands (faster-rcnn, mask-rcnn)."""
    opts = [
        click.option("--data", required=True,
                     help="dataset folder or card name (built); several: A,B@K (K frames of B per epoch)"),
        click.option("--epochs", default=30, show_default=True, type=click.IntRange(1),
                     help="passes over the training split"),
        click.option("--imgsz", default=416, show_default=True, type=click.IntRange(64),
                     help="short side the network resizes to (torchvision min_size)"),
        click.option("--out", required=True, type=click.Path(file_okay=False), help="output folder"),
        click.option("--arch", default="mobilenet_v3_large_fpn", show_default=True, type=click.Choice(archs),
                     help=arch_help),
        click.option("--weights", default=None,
                     help="initial checkpoint (e.g. torchvision's COCO file); default: scratch"),
        click.option("--batch", default=4, show_default=True, type=click.IntRange(1), help="images per step"),
        click.option("--lr", default=1e-3, show_default=True, type=click.FloatRange(0, min_open=True),
                     help="peak learning rate"),
        click.option("--split", default="train", show_default=True, help="split trained on"),
        click.option("--device", default=None, help="cpu | cuda (default: cuda where present)"),
        click.option("--threads", default=2, show_default=True, type=click.IntRange(1), help="CPU threads"),
        click.option("--seed", default=0, show_default=True, help="seed of the initialisation and the data order"),
        click.option("--resume", is_flag=True, help="go on from <out>/last.pt"),
        click.option("--overwrite", is_flag=True, help="replace an earlier run in --out with a fresh one"),
        click.option("--no-progress", is_flag=True, help="no progress bar"),
        click.option("--scales", default=None, callback=_int_list, metavar="S1,S2,...",
                     help="short sides drawn per batch in training (multi-scale) [default: --imgsz]"),
        click.option("--mosaic", "mosaic_p", default=0.0, show_default=True, type=click.FloatRange(0, 1),
                     help="share of training images made 2 x 2 mosaics (smaller, more fruits per image)"),
        click.option("--max-size", default=None, type=click.IntRange(64),
                     help="long-side cap of the network's resize (torchvision max_size) [default: 1333]"),
    ]

    def deco(f):
        for o in reversed(opts):
            f = o(f)
        return f
    return deco


def _train_detector(kind: str, no_progress: bool, **kw) -> None:
    from ..training.faster_rcnn import train as run

    _run(run, **kw, progress=not no_progress, command=_command(), kind=kind)


@train.command("faster-rcnn")
@_detector_options(["mobilenet_v3_large_fpn", "resnet50_fpn", "efficientnet_lite0_fpn"],
                   "backbone: MobileNetV3 for the CPU (from scratch), ResNet-50 as in the paper, ImageNet "
                   "EfficientNet-Lite0 (pretrained, the shipped model)")
def faster_rcnn(**kw):
    """Train the Faster R-CNN fruit detector (from scratch unless --weights)."""
    _train_detector("faster-rcnn", **kw)


@train.command("mask-rcnn")
@_detector_options(["mobilenet_v3_large_fpn", "resnet50_fpn", "resnet50_fpn_v2"],
                   "backbone: MobileNetV3 for the CPU, torchvision's maskrcnn_resnet50_fpn(_v2)")
def mask_rcnn(**kw):
    """Train torchvision Mask R-CNN on fruit / peduncle / main-stem masks (from scratch unless --weights)."""
    _train_detector("mask-rcnn", **kw)


@train.command("yolo-seg")
@click.option("--data", required=True, help="dataset folder or card name (built)")
@click.option("--epochs", default=50, show_default=True, type=click.IntRange(1), help="passes over the training split")
@click.option("--imgsz", default=416, show_default=True, type=click.IntRange(32), help="ultralytics imgsz")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="output folder")
@click.option("--size", default="n", show_default=True, type=click.Choice(["n", "s", "m", "l", "x"]),
              help="YOLOv8-seg model size")
@click.option("--batch", default=8, show_default=True, type=click.IntRange(1), help="images per step")
@click.option("--device", default=None, help="cpu | cuda (default: cuda where present)")
@click.option("--threads", default=2, show_default=True, type=click.IntRange(1), help="CPU threads")
@click.option("--seed", default=0, show_default=True, help="seed of the initialisation and the data order")
@click.option("--val-data", default=None, help="dataset whose val split is validated on (default: --data)")
@click.option("--weights", default=None, type=click.Path(dir_okay=False),
              help="ultralytics checkpoint to start from (default: scratch)")
@click.option("--warmup-epochs", default=3.0, show_default=True, type=click.FloatRange(0),
              help="learning-rate warm-up (ultralytics' default 3)")
@click.option("--resume", is_flag=True, help="go on from <out>/run/weights/last.pt")
@click.option("--overwrite", is_flag=True, help="replace an earlier run in --out with a fresh one")
@click.option("--no-progress", is_flag=True, help="no progress bar")
def yolo_seg(data, epochs, imgsz, out, size, batch, device, threads, seed, val_data, weights, warmup_epochs,
             resume, overwrite, no_progress):
    """Train YOLOv8-seg (fruit / peduncle / main_stem) from scratch or --weights, offline (needs 'make yolo')."""
    from ..training.yolo_seg import train as run

    _run(run, overwrite=overwrite, data=data, out=out, epochs=epochs, imgsz=imgsz, batch=batch, size=size,
         device=device, resume=resume, seed=seed, threads=threads, progress=not no_progress, command=_command(),
         val_data=val_data, weights=weights, warmup_epochs=warmup_epochs)


@train.command("stem-seg")
@click.option("--data", required=True, help="dataset folder or card name (built); several joined by commas")
@click.option("--epochs", default=16, show_default=True, type=click.IntRange(2), help="epochs")
@click.option("--steps", "steps_per_epoch", default=30, show_default=True, type=click.IntRange(1),
              help="optimiser steps per epoch (random 256 x 256 crops)")
@click.option("--batch", default=8, show_default=True, type=click.IntRange(1), help="crops per step")
@click.option("--lr", default=2e-3, show_default=True, type=click.FloatRange(0, min_open=True), help="peak learning rate")
@click.option("--width", default=16, show_default=True, type=click.IntRange(4), help="channels of the first level")
@click.option("--levels", default=4, show_default=True, type=click.Choice(["4", "6"]),
              callback=lambda c, p, v: int(v), help="U-Net levels (6: a receptive field that spans whole fruits)")
@click.option("--split", default="train", show_default=True, help="split trained on")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="output folder")
@click.option("--device", default=None, help="cpu | cuda (default: cuda where present)")
@click.option("--threads", default=2, show_default=True, type=click.IntRange(1), help="CPU threads")
@click.option("--seed", default=0, show_default=True, help="seed of the initialisation and the crops")
@click.option("--fruit/--no-fruit", default=True, show_default=True,
              help="also label fruit pixels (two-stage turns a detector's box masks into fruit masks with them)")
@click.option("--fruit-instances", is_flag=True,
              help="fruit edge / core outputs instead (the unet-seg model: fruit instances too)")
@click.option("--ped-share", default=0.7, show_default=True, type=click.FloatRange(0, 1),
              help="share of the crops centred on a peduncle pixel")
@click.option("--depth-dropout", default=0.0, show_default=True, type=click.FloatRange(0, 1),
              help="share of the crops with the depth channel zeroed (so that RGB-only photos work)")
@click.option("--init", default=None, type=click.Path(dir_okay=False, exists=True),
              help="stem-seg / unet-seg checkpoint to start from (default: scratch)")
@click.option("--scale", default=None, nargs=2, type=click.FloatRange(0.1, 10),
              help="zoom range LO HI of the crops (log-uniform; e.g. 0.5 1.6 for photos of any scale)")
@click.option("--photo-aug", is_flag=True, help="camera-like augmentation: blur, hue / saturation, JPEG")
@click.option("--resume", is_flag=True, help="go on from <out>/last.pt")
@click.option("--overwrite", is_flag=True, help="replace an earlier run in --out with a fresh one")
@click.option("--no-progress", is_flag=True, help="no per-epoch lines")
def stem_seg(no_progress, **kw):
    """Train stem-seg (peduncle / main stem per pixel at full resolution, RGB-D U-Net); with --fruit-instances,
    the unet-seg network (fruit instances as well)."""
    from ..training.stem_seg import train as run

    _run(run, progress=not no_progress, command=_command(), **kw)


@train.command("pack")
@click.option("--data", required=True, help="dataset folder or card name (built); several joined by commas")
@click.option("--split", default="train", show_default=True, help="split packed")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="the pack file (.tvpack)")
@click.option("--budget-mb", default=30.0, show_default=True, type=click.FloatRange(1),
              help="size limit (the device machine takes 64 MiB with the repository, itself about 29 MiB)")
@click.option("--no-fruit-instances", is_flag=True, help="stem-seg targets (one fruit class) instead of unet-seg's")
@click.option("--overwrite", is_flag=True, help="replace an existing pack")
def pack_cmd(data, split, out, budget_mb, no_fruit_instances, overwrite):
    """Pack a split's training inputs and targets into one small file for an accelerator (training/pack.py);
    'train stem-seg --data FILE.tvpack' trains on it (tools/device_train.sh)."""
    from ..data import DatasetError
    from ..training.pack import pack

    try:
        m = pack(data, out, split, budget_mb, not no_fruit_instances, overwrite)
    except (DatasetError, FileExistsError, ValueError) as e:
        raise click.ClickException(str(e)) from None
    click.echo(f"wrote {out}: {m['frames']} of {m['of']} frames {m['frames_per_dataset']}, "
               f"{m['bytes'] / 2**20:.1f} MiB")


if __name__ == "__main__":
    train()
