"""Train ``stem-seg`` (tomatovision.models.stem_seg): per-pixel background / peduncle / main stem on RGB-D.

Random 256 x 256 crops of the training split, most of them centred on a peduncle pixel (peduncles are 0.03 %
of the pixels); horizontal flips and brightness / contrast jitter (never vertical flips: a peduncle grows above
its fruit); weighted cross-entropy plus a soft Dice term on the peduncle class. Every epoch writes
``<out>/last.pt`` (``resume=True`` goes on from it); the end result is ``<out>/model.pt``. With ``fruit`` (the default) the network also labels fruit pixels, which
``two-stage`` uses to turn a detector's box masks into fruit masks.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from ..data import DatasetError
from ..models import weights as W
from ..models.stem_seg import CLASSES, build_net
from . import PACK_SUFFIX, annotations_sha256, append_log, resolve_device
from .targets import dataset_frames

LAST = "last.pt"
FINAL = "model.pt"
CROP = 256
CLASS_WEIGHTS = (1.0, 8.0, 3.0)  # background, peduncle, main stem
FRUIT_WEIGHT = 1.0  # the optional fruit output
INSTANCE_WEIGHTS = (2.0, 1.5)  # fruit edge, fruit core (unet-seg)


def load_frames(data, split: str = "train", max_frames: int | None = None, fruit: bool = False,
                fruit_instances: bool = False):
    """(inputs [(4, H, W) float16], labels [(H, W) uint8], dataset paths) of one split of each dataset in
    ``data`` (a folder or card, or a training pack ``.tvpack``, or several joined by commas; frame sizes may
    differ): :func:`tomatovision.training.targets.dataset_frames` per dataset, :func:`.pack.load_pack` per pack.
    ``max_frames`` is per dataset."""
    from .pack import load_pack

    xs, ys, paths = [], [], []
    for one in [d.strip() for d in str(data).split(",") if d.strip()]:
        if one.endswith(PACK_SUFFIX):  # a training pack (training/pack.py): the targets are already in it
            px, py, meta = load_pack(one)
            if bool(meta["fruit_instances"]) != bool(fruit_instances):
                raise DatasetError(Path(one), "meta.json:fruit_instances",
                                   f"{meta['fruit_instances']}, but this training needs {bool(fruit_instances)}")
            xs += px[:max_frames] if max_frames else px
            ys += py[:max_frames] if max_frames else py
            paths.append(Path(one))
            continue
        x, y, path = dataset_frames(one, split, max_frames, fruit, fruit_instances)
        xs += x
        ys += y
        paths.append(path)
    return xs, ys, paths


def _photo_aug(a: np.ndarray, rng) -> np.ndarray:
    """Camera-like augmentation of a crop's RGB (sim-to-real): blur, hue / saturation shift, JPEG re-coding."""
    import cv2

    rgb = np.ascontiguousarray(np.moveaxis(a[:3], 0, -1))
    if rng.random() < 0.4:
        rgb = cv2.GaussianBlur(rgb, (0, 0), float(rng.uniform(0.4, 1.6)))
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    hsv[..., 0] = (hsv[..., 0] + np.float32(rng.uniform(-10, 10))) % 360
    hsv[..., 1] = np.clip(hsv[..., 1] * np.float32(rng.uniform(0.7, 1.4)), 0, 1)
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    if rng.random() < 0.5:
        u8 = np.clip(rgb * 255 + 0.5, 0, 255).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", u8, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(45, 96))])
        rgb = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED).astype(np.float32) / 255
    a[:3] = np.moveaxis(rgb, -1, 0)
    return a


def _crops(x, y, n, rng, ped_share: float = 0.7, depth_dropout: float = 0.0, scale: tuple | None = None,
           photo_aug: bool = False):
    """``n`` random crops (float32 inputs, int64 labels) with flips and photometric jitter; a share
    ``depth_dropout`` of them with the depth channel zeroed (as an RGB-only image has it); ``scale``: a
    (lo, hi) range of zoom factors drawn log-uniformly (the crop is cut at CROP / zoom and resized);
    ``photo_aug``: :func:`_photo_aug`."""
    import cv2

    cx = np.empty((n, 4, CROP, CROP), np.float32)
    cy = np.empty((n, CROP, CROP), np.int64)
    for i in range(n):
        k = int(rng.integers(len(x)))
        H, W = y[k].shape
        zoom = float(np.exp(rng.uniform(*np.log(scale)))) if scale else 1.0
        c = int(min(round(CROP / zoom), H, W))
        ped = np.argwhere(y[k] == 1) if rng.random() < ped_share else np.empty((0, 2))
        if len(ped):
            v, u = ped[int(rng.integers(len(ped)))]
            v0 = int(np.clip(v - rng.integers(c // 4, 3 * c // 4), 0, H - c))
            u0 = int(np.clip(u - rng.integers(c // 4, 3 * c // 4), 0, W - c))
        else:
            v0, u0 = int(rng.integers(H - c + 1)), int(rng.integers(W - c + 1))
        a = x[k][:, v0:v0 + c, u0:u0 + c].astype(np.float32)
        b = y[k][v0:v0 + c, u0:u0 + c]
        if c != CROP:
            a = np.moveaxis(cv2.resize(np.moveaxis(a, 0, -1), (CROP, CROP), interpolation=cv2.INTER_LINEAR), -1, 0)
            a[3] = cv2.resize(x[k][3, v0:v0 + c, u0:u0 + c].astype(np.float32), (CROP, CROP),
                              interpolation=cv2.INTER_NEAREST)
            b = cv2.resize(b, (CROP, CROP), interpolation=cv2.INTER_NEAREST)
        if rng.random() < 0.5:
            a, b = a[:, :, ::-1], b[:, ::-1]
        a = np.ascontiguousarray(a)
        a[:3] = np.clip((a[:3] - 0.5) * rng.uniform(0.8, 1.25) + 0.5 + rng.uniform(-0.08, 0.08)
                        + rng.uniform(-0.03, 0.03, (3, 1, 1)), 0, 1)
        if photo_aug:
            a = _photo_aug(a, rng)
        if depth_dropout and rng.random() < depth_dropout:
            a[3] = 0.0
        cx[i], cy[i] = a, b
    return cx, cy


def train(data, out, *, epochs: int = 30, steps_per_epoch: int = 60, batch: int = 8, lr: float = 2e-3,
          width: int = 16, split: str = "train", device: str | None = None, threads: int = 2, seed: int = 0,
          resume: bool = False, progress: bool = True, max_frames: int | None = None,
          command: str | None = None, fruit: bool = True, fruit_instances: bool = False,
          ped_share: float = 0.7, depth_dropout: float = 0.0, init: str | Path | None = None,
          scale: tuple[float, float] | None = None, photo_aug: bool = False, levels: int = 4) -> Path:
    """Train and write ``<out>/model.pt`` (fp16 tomatovision checkpoint); returns its path. ``fruit_instances``:
    the unet-seg targets (fruit edge / core); ``init``: a stem-seg checkpoint to start from (output channels it
    lacks start from its last one, the fruit output)."""
    import torch
    from torch import nn

    out = Path(out)
    torch.set_num_threads(int(threads))
    dev = resolve_device(device)
    torch.manual_seed(seed)
    fruit = fruit or fruit_instances
    x, y, paths = load_frames(data, split, max_frames, fruit, fruit_instances)
    out.mkdir(parents=True, exist_ok=True)  # after the data is read: a refused run leaves nothing
    net = build_net(width, fruit, fruit_instances, levels)
    if init is not None and not (resume and (out / LAST).is_file()):  # a resumed run has its own weights
        _init_from(net, init)
    net = net.to(dev)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    total = epochs * steps_per_epoch
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=total, pct_start=0.1)
    start, spent = 0, 0.0
    if resume and (out / LAST).is_file():
        st = torch.load(out / LAST, map_location="cpu", weights_only=False)
        net.load_state_dict(st["state_dict"])
        opt.load_state_dict(st["opt"])
        sched.load_state_dict(st["sched"])
        start, spent = int(st["epoch"]), float(st.get("train_time_s", 0.0))
    extra = INSTANCE_WEIGHTS if fruit_instances else ((FRUIT_WEIGHT,) if fruit else ())
    ce = nn.CrossEntropyLoss(weight=torch.tensor(CLASS_WEIGHTS + extra, device=dev))
    rng = np.random.default_rng([seed, start])
    for epoch in range(start, epochs):
        net.train()
        t0, losses = time.perf_counter(), []
        for _ in range(steps_per_epoch):
            cx, cy = _crops(x, y, batch, rng, ped_share, depth_dropout, scale, photo_aug)
            xb, yb = torch.from_numpy(cx).to(dev), torch.from_numpy(cy).to(dev)
            logits = net(xb)
            p = torch.softmax(logits, 1)[:, 1]
            t = (yb == 1).float()
            dice = 1 - (2 * (p * t).sum() + 1) / (p.sum() + t.sum() + 1)
            loss = ce(logits, yb) + dice
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(loss.item())
        spent += time.perf_counter() - t0
        msg = f"epoch {epoch + 1}/{epochs} loss {np.mean(losses):.4f} ({time.perf_counter() - t0:.0f} s)"
        if progress:
            print(msg, file=sys.stderr, flush=True)
        append_log(out / "train_log.jsonl", {"epoch": epoch + 1, "loss": float(np.mean(losses)), "train_time_s": round(spent, 1)})
        torch.save({"state_dict": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                    "epoch": epoch + 1, "train_time_s": spent}, out / LAST)
    meta = {"model": "unet-seg" if fruit_instances else "stem-seg", "architecture": f"unet{levels}-w{width}-rgbd",
            "classes": list(CLASSES), "width": width, "levels": levels,
            "fruit_output": bool(fruit), "fruit_instances": bool(fruit_instances),
            "init_weights": None if init is None else str(init),
            "min_size": int(x[0].shape[1]), "train_time_s": round(spent, 1), "device": str(dev), "threads": int(threads),
            "command": command, "dataset": str(data), "split": split,
            "annotations_sha256": annotations_sha256(paths),
            "recipe": {"epochs": epochs, "steps_per_epoch": steps_per_epoch, "batch": batch, "lr": lr, "crop": CROP,
                       "class_weights": list(CLASS_WEIGHTS + extra), "seed": seed, "ped_share": ped_share,
                       "depth_dropout": depth_dropout, "scale": list(scale) if scale else None,
                       "photo_aug": bool(photo_aug)}}
    return W.save_checkpoint(out / FINAL, net.state_dict(), meta)


def _init_from(net, init) -> None:
    """Load a stem-seg checkpoint into ``net``: head channels it lacks are copied from its last one; layers it
    lacks or whose shape differs (more levels) keep their fresh initialisation."""
    sd = {k: v.float() for k, v in W.load_torch(Path(init))["state_dict"].items()}
    own = net.state_dict()
    for k in ("head.weight", "head.bias"):
        src, dst = sd[k], own[k].clone()
        n = min(len(src), len(dst))
        dst[:n] = src[:n]
        dst[n:] = src[-1]
        sd[k] = dst
    net.load_state_dict({k: v for k, v in sd.items() if k in own and own[k].shape == v.shape}, strict=False)


__all__ = ["train", "load_frames"]
