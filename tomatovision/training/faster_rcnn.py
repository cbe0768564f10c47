"""Train the torchvision detectors, ``faster-rcnn`` (fruit boxes) and ``mask-rcnn`` (fruit / peduncle /
main-stem masks), from scratch (or from a checkpoint) on a tomatovision dataset.

Resumable: every epoch writes ``<out>/last.pt`` (model, optimiser, schedule, epoch); ``resume=True`` goes on
from it. The end result is ``<out>/model.pt``, an fp16 tomatovision checkpoint that ``models.get`` loads.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from ..data import DatasetError, load
from ..data.cards import resolve
from ..models import weights as W
from ..models.faster_rcnn import CLASSES, DEFAULT_CONFIG, FasterRCNN
from ..models.mask_rcnn import CLASSES as MASK_CLASSES
from ..models.mask_rcnn import MaskRCNN

KINDS = {"faster-rcnn": (FasterRCNN, CLASSES, False), "mask-rcnn": (MaskRCNN, MASK_CLASSES, True)}
from . import append_log, resolve_device

LAST = "last.pt"
FINAL = "model.pt"


def load_boxes(data, split: str = "train", max_frames: int | None = None, classes=CLASSES):
    """(rgb uint8 list, targets, dataset path) of one split; a target is ``{boxes: xyxy float32 (N, 4),
    labels: int64 (N,) (1 + index in classes), rles: [RLE]}`` (masks decoded per batch, to keep memory low).
    Crowd regions (VOC's ``difficult``) are left out of the targets."""
    path = resolve(data)
    ds = load(path).split(split)
    images, targets = [], []
    for k, s in enumerate(ds):
        if max_frames is not None and k >= max_frames:
            break
        keep = [i for i in s.instances if i.class_name in classes and i.bbox[2] >= 1 and i.bbox[3] >= 1
                and not (i.attributes or {}).get("difficult")]
        images.append(s.frame.rgb)
        targets.append({"boxes": np.asarray([(x, y, x + w, y + h) for x, y, w, h in (i.bbox for i in keep)],
                                            np.float32).reshape(-1, 4),
                        "labels": np.asarray([1 + classes.index(i.class_name) for i in keep], np.int64),
                        "rles": [i.rle for i in keep]})
    if not images:
        raise DatasetError(path, "images[].split", f"split {split!r} has no image")
    return images, targets, path


def parse_data(spec) -> list[tuple[str, int | None]]:
    """``"A,B@300"`` -> [("A", None), ("B", 300)]: datasets trained on together; ``@K`` draws K of that
    dataset's frames per epoch (a fresh draw each epoch), else every frame every epoch."""
    out = []
    for part in (spec if isinstance(spec, (list, tuple)) else str(spec).split(",")):
        name, _, k = str(part).strip().partition("@")
        if not name:
            raise ValueError(f"--data: empty dataset name in {spec!r}")
        if k and not (k.isdigit() and int(k) > 0):
            raise ValueError(f"--data: {part!r}: the frames per epoch after '@' must be a positive integer")
        out.append((name, int(k) if k else None))
    return out


def epoch_order(sizes: list[int], per_epoch: list[int | None], rng) -> np.ndarray:
    """Indices into the concatenated datasets for one epoch: all of a dataset without a quota, a random
    ``per_epoch`` draw (without replacement) of one with, shuffled together."""
    idx, start = [], 0
    for n, k in zip(sizes, per_epoch):
        idx.append(start + (rng.permutation(n) if k is None or k >= n else rng.choice(n, k, replace=False)))
        start += n
    return rng.permutation(np.concatenate(idx))


def mosaic(images, targets, idx, rng):
    """A 2 x 2 mosaic (YOLOv4's augmentation) of four images in the first one's size: each scaled to fit its
    quarter (aspect kept, grey padding), its boxes with it; boxes under 2 px are dropped. It halves the fruits'
    pixel size and doubles their count per image, as in photos taken from farther away."""
    import cv2

    h, w = images[idx[0]].shape[:2]
    th, tw = h // 2, w // 2
    canvas = np.full((h, w, 3), 114, np.uint8)
    boxes, labels = [], []
    for q, i in enumerate(idx):
        img = images[i]
        s = min(th / img.shape[0], tw / img.shape[1])
        nh, nw = max(1, int(round(img.shape[0] * s))), max(1, int(round(img.shape[1] * s)))
        oy, ox = (q // 2) * th, (q % 2) * tw
        canvas[oy:oy + nh, ox:ox + nw] = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA)
        b = targets[i]["boxes"] * np.float32(s) + np.array([ox, oy, ox, oy], np.float32)
        ok = ((b[:, 2] - b[:, 0]) >= 2) & ((b[:, 3] - b[:, 1]) >= 2)
        boxes.append(b[ok])
        labels.append(targets[i]["labels"][ok])
    return canvas, {"boxes": np.concatenate(boxes).reshape(-1, 4).astype(np.float32),
                    "labels": np.concatenate(labels).astype(np.int64), "rles": []}


def _batch(images, targets, idx, rng, device, masks: bool = False, mosaic_p: float = 0.0, pools=None):
    """Tensors of one batch: with probability ``mosaic_p`` an image becomes a mosaic of it and three others
    of its dataset (``pools``: index ranges of the datasets), then a random horizontal flip, brightness /
    contrast and per-channel gain (white balance) jitter."""
    import torch

    from ..instances import decode_mask

    xs, ts = [], []
    for i in idx:
        img0, tgt = images[i], targets[i]
        if mosaic_p > 0 and not masks and rng.random() < mosaic_p:
            lo, hi = next((a, b) for a, b in (pools or [(0, len(images))]) if a <= i < b)
            img0, tgt = mosaic(images, targets, [i, *rng.integers(lo, hi, 3)], rng)
        img = img0.astype(np.float32) / 255.0
        b = tgt["boxes"].copy()
        flip = rng.random() < 0.5
        if flip:
            img = img[:, ::-1]
            w = img.shape[1]
            b[:, [0, 2]] = w - b[:, [2, 0]]
        gain = rng.uniform(0.92, 1.08, 3).astype(np.float32)
        img = np.clip(((img - 0.5) * rng.uniform(0.8, 1.2) + 0.5 + rng.uniform(-0.1, 0.1)) * gain, 0, 1)
        xs.append(torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).to(device))
        t = {"boxes": torch.from_numpy(b).to(device), "labels": torch.from_numpy(tgt["labels"]).to(device)}
        if masks:
            m = np.stack([decode_mask(r) for r in tgt["rles"]]) if tgt["rles"] else \
                np.zeros((0,) + img.shape[:2], bool)
            t["masks"] = torch.from_numpy(np.ascontiguousarray(m[:, :, ::-1] if flip else m)).to(device)
        ts.append(t)
    return xs, ts


def lr_factor(it: int, total: int, warmup: int) -> float:
    """Linear warm-up then cosine decay to 5 % of the base rate."""
    if it < warmup:
        return (it + 1) / warmup
    p = (it - warmup) / max(1, total - warmup)
    return 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(p, 1.0)))


def precise_bn(net, images, n_images: int = 64, batch: int = 4, device: str = "cpu") -> int:
    """Recompute every BatchNorm's running mean / variance as the plain average over the batches of
    ``n_images`` training images (no gradient; ``momentum=None``, PyTorch's cumulative average). From scratch, BatchNorm's slow running averages (momentum 0.01 in MobileNetV3) lag
    the fast-changing activations so much that the network in eval mode scores nothing; this fixes it.
    Returns the number of BatchNorm layers updated."""
    import torch

    bns = [m for m in net.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if not bns:
        return 0
    saved = [b.momentum for b in bns]
    for b in bns:
        b.reset_running_stats()
        b.momentum = None  # cumulative average
    was_training = net.training
    net.train()
    idx = np.linspace(0, len(images) - 1, min(n_images, len(images))).round().astype(int)
    with torch.no_grad():
        for k in range(0, len(idx), batch):
            xs = [torch.from_numpy(np.ascontiguousarray(images[i])).permute(2, 0, 1).float().div_(255).to(device)
                  for i in idx[k:k + batch]]
            net.backbone(net.transform(xs)[0].tensors)
    for b, m in zip(bns, saved):
        b.momentum = m
    net.train(was_training)
    return len(bns)


def train(data, out, epochs: int = 30, imgsz: int = 416, batch: int = 4, lr: float = 1e-3,
          arch: str = "mobilenet_v3_large_fpn", weights=None, device: str | None = None, resume: bool = False,
          seed: int = 0, threads: int | None = 2, split: str = "train", max_frames: int | None = None,
          progress: bool = True, command: str = "", kind: str = "faster-rcnn", scales=None,
          mosaic_p: float = 0.0, max_size: int | None = None) -> Path:
    """Train and return the path of ``<out>/model.pt``; ``imgsz`` is torchvision's ``min_size`` (short side)
    at inference, ``scales`` the short sides drawn per batch in training (multi-scale; default ``imgsz``);
    ``data``: one dataset or several (``parse_data``: ``"tomato-real-v1,tomato-synth-v1@300"``);
    ``kind``: ``faster-rcnn`` (fruit boxes) or ``mask-rcnn`` (fruit / peduncle / main-stem masks)."""
    import torch
    from tqdm import tqdm

    if threads:
        torch.set_num_threads(threads)
    out = Path(out)
    dev = resolve_device(device)
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {sorted(KINDS)}, got {kind!r}")
    model_cls, classes, with_masks = KINDS[kind]
    specs = parse_data(data)
    images, targets, pools, data_paths = [], [], [], []
    for name, _ in specs:
        im, tg, p = load_boxes(name, split, max_frames, classes)
        pools.append((len(images), len(images) + len(im)))
        images += im
        targets += tg
        data_paths.append(p)
    data_path = data_paths[0] if len(data_paths) == 1 else data_paths
    sizes, per_epoch = [b - a for a, b in pools], [k for _, k in specs]
    steps_images = sum(n if k is None else min(n, k) for n, k in zip(sizes, per_epoch))
    extra = {} if max_size is None else {"max_size": max_size}
    model = model_cls(weights=weights, arch=None if weights else arch, device=dev, seed=seed,
                      untrained=weights is None, min_size=imgsz, **extra)
    net = model.net
    out.mkdir(parents=True, exist_ok=True)  # after the data and the model are read: a refused run leaves nothing
    train_sizes = tuple(int(x) for x in (scales or (imgsz,)))
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=1e-4)
    steps = math.ceil(steps_images / batch)
    total, warmup = epochs * steps, min(200, max(1, epochs * steps // 10))
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda it: lr_factor(it, total, warmup))
    meta = {"model": kind, "architecture": f"{kind.replace('-', '')}_{model.arch}", "classes": list(classes),
            **{k: v for k, v in DEFAULT_CONFIG.items()}, "min_size": imgsz, **extra,
            "train_scales": list(train_sizes), "mosaic": mosaic_p, "data_spec": [f"{n}@{k}" if k else n for n, k in specs],
            **({"box_head_dim": net.roi_heads.box_head.fc7.out_features} if kind == "faster-rcnn" else {}),
            "fpn_channels": net.backbone.out_channels, "dataset": str(data),
            "dataset_path": str(data_path) if not isinstance(data_path, list) else [str(p) for p in data_path],
            "split": split, "epochs": epochs, "batch": batch, "lr": lr,
            "seed": seed, "command": command, "init_weights": None if weights is None else str(weights)}
    start = 0
    if resume and (out / LAST).is_file():
        ck = W.load_torch(out / LAST)
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        start = int(ck["epoch"]) + 1
        cmds = list(ck["meta"].get("resume_commands", [])) + [command]
        meta = {**ck["meta"], "epochs": epochs, "resume_commands": cmds}
        print(f"resuming from {out / LAST} at epoch {start}/{epochs}", file=sys.stderr)
    elif resume:
        print(f"--resume: no {out / LAST} yet, starting from scratch", file=sys.stderr)
    log = out / "train_log.jsonl"
    if start == 0 and log.exists():
        log.unlink()  # a fresh run starts a fresh log
    t0 = time.time()
    for epoch in range(start, epochs):
        net.train()
        net.transform.min_size = train_sizes  # torchvision draws one per batch in training
        t_epoch = time.time()
        rng = np.random.default_rng([seed, epoch])
        order = epoch_order(sizes, per_epoch, rng)
        sums: dict[str, float] = {}
        bar = tqdm(range(steps), desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, file=sys.stderr,
                   mininterval=5)
        for k in bar:
            xs, ts = _batch(images, targets, order[k * batch:(k + 1) * batch], rng, dev, with_masks, mosaic_p, pools)
            losses = net(xs, ts)
            loss = sum(losses.values())
            if not torch.isfinite(loss):
                raise FloatingPointError(f"loss is {float(loss)} at epoch {epoch + 1}, step {k}: lower --lr")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            sched.step()
            for name, v in losses.items():
                sums[name] = sums.get(name, 0.0) + v.item()
            sums["loss"] = sums.get("loss", 0.0) + loss.item()
            bar.set_postfix(loss=f"{sums['loss'] / (k + 1):.3f}")
        rec = {"epoch": epoch + 1, "lr": opt.param_groups[0]["lr"], "elapsed_s": round(time.time() - t0, 1),
               "epoch_s": round(time.time() - t_epoch, 1),
               **{n: round(v / steps, 4) for n, v in sums.items()}}
        append_log(log, rec)
        print(rec, file=sys.stderr, flush=True)
        torch.save({"model": net.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                    "epoch": epoch, "meta": meta}, out / f"{LAST}.tmp")
        (out / f"{LAST}.tmp").replace(out / LAST)
    net.transform.min_size = (imgsz,)
    if start >= epochs:
        print(f"{out / LAST} already holds all {epochs} epochs: finalising it", file=sys.stderr)
    n_bn = precise_bn(net, images, device=dev)
    train_time = training_time(_read_log(log))
    return W.save_checkpoint(out / FINAL, net.state_dict(), {**meta, "train_time_s": round(train_time, 1),
                                                             "precise_bn_layers": n_bn})


def training_time(recs: list[dict]) -> float:
    """Seconds spent in epochs, summed over every run (``epoch_s``, else the step of ``elapsed_s``, which
    restarts at 0 in a resumed run)."""
    total, prev = 0.0, 0.0
    for r in recs:
        e = float(r.get("elapsed_s", 0.0))
        total += float(r["epoch_s"]) if "epoch_s" in r else (e - prev if e >= prev else e)
        prev = e
    return total


def _read_log(path: Path) -> list[dict]:
    import json

    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.is_file() else []
