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

from ..data import DatasetError, load
from ..data.cards import resolve
from ..models import weights as W
from ..models.stem_seg import CLASSES, FRUIT, build_net, inputs
from . import append_log, resolve_device

LAST = "last.pt"
FINAL = "model.pt"
CROP = 256
CLASS_WEIGHTS = (1.0, 8.0, 3.0)  # background, peduncle, main stem
FRUIT_WEIGHT = 1.0  # the optional fruit output


def load_frames(data, split: str = "train", max_frames: int | None = None, fruit: bool = False):
    """(inputs (N, 4, H, W) float16, labels (N, H, W) uint8, dataset path) of one split; label k = 1 + index
    in CLASSES (with ``fruit``, fruit pixels len(CLASSES) + 1), 0 elsewhere (visible masks: no overlaps)."""
    path = resolve(data)
    ds = load(path).split(split)
    xs, ys = [], []
    for k, s in enumerate(ds):
        if max_frames is not None and k >= max_frames:
            break
        y = np.zeros(s.frame.depth.shape, np.uint8)
        for inst in s.instances:
            if inst.class_name in CLASSES:
                y[inst.mask] = 1 + CLASSES.index(inst.class_name)
            elif fruit and inst.class_name == FRUIT:
                y[inst.mask] = 1 + len(CLASSES)
        xs.append(inputs(s.frame.rgb, s.frame.depth).astype(np.float16))
        ys.append(y)
    if not xs:
        raise DatasetError(path, "images[].split", f"split {split!r} has no image")
    return np.stack(xs), np.stack(ys), path


def _crops(x, y, n, rng, ped_share: float = 0.7):
    """``n`` random crops (float32 inputs, int64 labels) with flips and photometric jitter."""
    N, _, H, W = x.shape
    cx = np.empty((n, 4, CROP, CROP), np.float32)
    cy = np.empty((n, CROP, CROP), np.int64)
    for i in range(n):
        k = int(rng.integers(N))
        ped = np.argwhere(y[k] == 1) if rng.random() < ped_share else np.empty((0, 2))
        if len(ped):
            v, u = ped[int(rng.integers(len(ped)))]
            v0 = int(np.clip(v - rng.integers(CROP // 4, 3 * CROP // 4), 0, H - CROP))
            u0 = int(np.clip(u - rng.integers(CROP // 4, 3 * CROP // 4), 0, W - CROP))
        else:
            v0, u0 = int(rng.integers(H - CROP + 1)), int(rng.integers(W - CROP + 1))
        a = x[k, :, v0:v0 + CROP, u0:u0 + CROP].astype(np.float32)
        b = y[k, v0:v0 + CROP, u0:u0 + CROP]
        if rng.random() < 0.5:
            a, b = a[:, :, ::-1], b[:, ::-1]
        a[:3] = np.clip((a[:3] - 0.5) * rng.uniform(0.8, 1.25) + 0.5 + rng.uniform(-0.08, 0.08)
                        + rng.uniform(-0.03, 0.03, (3, 1, 1)), 0, 1)
        cx[i], cy[i] = a, b
    return cx, cy


def train(data, out, *, epochs: int = 30, steps_per_epoch: int = 60, batch: int = 8, lr: float = 2e-3,
          width: int = 16, split: str = "train", device: str | None = None, threads: int = 2, seed: int = 0,
          resume: bool = False, progress: bool = True, max_frames: int | None = None,
          command: str | None = None, fruit: bool = True) -> Path:
    """Train and write ``<out>/model.pt`` (fp16 tomatovision checkpoint); returns its path."""
    import torch
    from torch import nn

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(int(threads))
    dev = resolve_device(device)
    torch.manual_seed(seed)
    x, y, path = load_frames(data, split, max_frames, fruit)
    net = build_net(width, fruit).to(dev)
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
    ce = nn.CrossEntropyLoss(weight=torch.tensor(CLASS_WEIGHTS + ((FRUIT_WEIGHT,) if fruit else ()), device=dev))
    rng = np.random.default_rng([seed, start])
    for epoch in range(start, epochs):
        net.train()
        t0, losses = time.perf_counter(), []
        for _ in range(steps_per_epoch):
            cx, cy = _crops(x, y, batch, rng)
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
    meta = {"model": "stem-seg", "architecture": f"unet4-w{width}-rgbd", "classes": list(CLASSES), "width": width,
            "fruit_output": bool(fruit),
            "min_size": int(x.shape[2]), "train_time_s": round(spent, 1), "device": str(dev), "threads": int(threads),
            "command": command, "dataset": str(data), "split": split,
            "annotations_sha256": W.sha256(Path(path) / "annotations.json"),
            "recipe": {"epochs": epochs, "steps_per_epoch": steps_per_epoch, "batch": batch, "lr": lr, "crop": CROP,
                       "class_weights": list(CLASS_WEIGHTS), "seed": seed}}
    return W.save_checkpoint(out / FINAL, net.state_dict(), meta)


__all__ = ["train", "load_frames"]
