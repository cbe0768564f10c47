"""Generate a labelled RGB-D dataset from procedural scenes (``tomatovision synth``)."""
from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import cv2
import numpy as np

from .. import __version__
from .. import sweep
from ..camera import CAMERA_MODELS, CameraIntrinsics
from ..frame import RGBDFrame
from ..instances import Instance, Instances
from ..data.writer import DatasetWriter
from ..parallel import pool
from ..outputs import atomic_dir
from ..data.schema import ANNOTATIONS
from .labels import fruit_label
from ..depth_noise import DepthNoiseModel
from .render import render
from .styles import sample_scene

MIN_AREA_PX = 12  # instances with fewer visible pixels are not annotated


def frame_rng(seed: int, k: int) -> np.random.Generator:
    """Per-frame generator: frames are independent, so parallel runs give the same bytes."""
    return np.random.default_rng([int(seed), int(k)])


def make_frame(seed: int, k: int, camera: str, image_id: int, z_range=(0.15, 0.8), noise_scale: float = 1.0,
               protocol: dict | None = None, style: str = "v1"):
    """Sample, render and label frame ``k``: returns (RGBDFrame, Instances, [FruitLabel]); ``protocol`` is the
    approach label's (tomatovision.sweep.protocol); ``style``: synth.scene.STYLES."""
    rng = frame_rng(seed, k)
    intr = CameraIntrinsics.from_model(camera)
    scene = sample_scene(rng, z_range=z_range, style=style)
    r = render(scene, intr, DepthNoiseModel.for_camera(camera, noise_scale), rng)
    counts = np.bincount(r.object_ids.ravel() + 1, minlength=len(r.objects) + 1)[1:]
    ids_f = np.asfortranarray(r.object_ids)  # masks compared in Fortran order encode without a copy
    inst = Instances(image_size=(intr.height, intr.width))
    fruits = []
    fruit_ids = {}
    for gid, (kind, i) in enumerate(r.objects):  # fruits first (objects are ordered fruits, tubes, parts)
        if kind != "fruit" or counts[gid] < MIN_AREA_PX:
            continue
        fid = image_id * 100 + i
        fruit_ids[i] = fid
        inst.append(Instance.from_mask("fruit", ids_f == gid, fruit_id=fid,
                                       attributes={"ripeness": scene.fruits[i].ripeness}))
        fruits.append(fruit_label(scene.fruits[i], scene, intr, int(counts[gid]), fid, protocol))
    for gid, (kind, i) in enumerate(r.objects):
        if kind in ("fruit", "clutter") or counts[gid] < MIN_AREA_PX:  # clutter (photo style) is not labelled
            continue
        owner = scene.tubes[i].fruit_id if kind in ("peduncle", "main_stem") else scene.parts[i].fruit_id
        inst.append(Instance.from_mask(kind, ids_f == gid, fruit_id=fruit_ids.get(owner)))
    return RGBDFrame(r.rgb, r.depth, intr, image_id), inst, fruits


def _work(args):
    cv2.setNumThreads(1)
    root, seed, k, camera, image_id, split, z_range, noise_scale, protocol, style = args
    frame, inst, fruits = make_frame(seed, k, camera, image_id, z_range, noise_scale, protocol, style)
    w = DatasetWriter.__new__(DatasetWriter)
    w.root = Path(root)
    rec = {"file_name": f"rgb/{image_id:06d}.png", "depth_file": f"depth/{image_id:06d}.png"}
    w.write_pngs(frame, rec)
    return image_id, split, frame.intrinsics, inst, fruits


def assign_splits(n: int, fractions: dict[str, float], seed: int) -> list[str]:
    """Deterministic split per frame from fractions (shuffled with the seed)."""
    names = list(fractions)
    cum = np.cumsum([fractions[s] for s in names])
    cum = cum / cum[-1]
    order = np.random.default_rng([int(seed), 7919]).permutation(n)
    out = [""] * n
    for rank, k in enumerate(order):
        out[k] = names[int(np.searchsorted(cum, (rank + 0.5) / n))]
    return out


def generate(out: str | Path, frames: int, seed: int = 0, camera: str = "d405",
             splits: dict[str, float] | None = None, workers: int | None = None, z_range=(0.15, 0.8),
             noise_scale: float = 1.0, progress: bool = True, info: dict | None = None,
             overwrite: bool = False, label_protocol: dict | None = None, style: str = "v1") -> Path:
    """Write ``frames`` labelled RGB-D frames to ``out``: built beside it and renamed into place; an existing
    non-empty ``out`` is refused (FileExistsError) unless ``overwrite``, which replaces it whole.

    ``z_range`` (m) bounds the fruit distances; a range reaching inside the camera's minimum depth range warns
    (those fruits get no depth). ``label_protocol``: tomatovision.sweep.protocol(...) (defaults: 40 mm, 0.25 m).
    ``style``: ``v1`` (the benchmark's scenes) or ``photo`` (synth/photo.py, sim-to-real)."""
    CameraIntrinsics.from_model(camera)  # validates the name
    from .scene import STYLES

    if style not in STYLES:
        raise ValueError(f"unknown generator style {style!r}; known: {list(STYLES)}")
    z_range = check_z_range(z_range, camera)
    label_protocol = sweep.protocol(**(label_protocol or {}))
    if not math.isfinite(noise_scale) or noise_scale < 0:
        raise ValueError(f"noise_scale must be a finite number >= 0, got {noise_scale!r}")
    if int(frames) < 1:
        raise ValueError(f"frames must be >= 1, got {frames!r}")
    with atomic_dir(out, overwrite) as tmp:
        _generate(tmp, frames, seed, camera, splits, workers, z_range, noise_scale, progress, info, label_protocol,
                  style)
    return Path(out) / ANNOTATIONS


def check_z_range(z_range, camera: str) -> tuple[float, float]:
    """Validate a fruit-distance range (m) and warn when it reaches inside the camera's minimum depth range."""
    try:
        lo, hi = (float(z) for z in z_range)
    except (TypeError, ValueError):
        raise ValueError(f"z_range must be two numbers (metres), got {z_range!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or not 0.05 <= lo < hi - 0.1 or hi > 5.0:
        raise ValueError(f"z_range must satisfy 0.05 <= near < far - 0.1 <= 4.9 m, got [{lo}, {hi}]")
    min_z = CAMERA_MODELS[camera]["min_z"]
    if lo < min_z:
        warnings.warn(f"z_range starts at {lo:g} m, inside the {camera} camera's minimum depth range "
                      f"({min_z:g} m): fruit nearer than that gets no depth, and the position and pose "
                      f"estimators must refuse it", stacklevel=3)
    return lo, hi


def _generate(out: Path, frames: int, seed: int, camera: str, splits, workers, z_range, noise_scale: float,
              progress: bool, info: dict | None, label_protocol: dict, style: str = "v1") -> Path:
    splits = splits or {"train": 0.7, "val": 0.15, "test": 0.15}
    split_of = assign_splits(frames, splits, seed)
    meta = {"generator": "tomatovision.synth", "version": __version__, "seed": seed, "camera": camera,
            "frames": frames, "z_range": list(z_range), "noise_scale": noise_scale,
            "label_protocol": label_protocol, **({"style": style} if style != "v1" else {}), **(info or {})}
    writer = DatasetWriter(out, info=meta)
    jobs = [(str(out), seed, k, camera, k + 1, split_of[k], tuple(z_range), noise_scale, label_protocol, style)
            for k in range(frames)]
    workers = workers or min(os.cpu_count() or 1, 4)
    from tqdm import tqdm

    bar = tqdm(total=frames, desc="synth", unit="frame", disable=not progress)
    if workers > 1 and frames > 1:
        with pool(workers) as workers_pool:  # forkserver, not fork (tomatovision.parallel)
            results = workers_pool.imap(_work, jobs, chunksize=4)
            for res in results:
                _record(writer, *res)
                bar.update()
    else:
        for j in jobs:
            _record(writer, *_work(j))
            bar.update()
    bar.close()
    return writer.close()


def _record(writer: DatasetWriter, image_id, split, intr, inst, fruits) -> None:
    frame_stub = RGBDFrame.__new__(RGBDFrame)
    frame_stub.intrinsics = intr
    writer.record_image(frame_stub, image_id, split, None)
    labels = {f.fruit_id: f for f in fruits}
    for i in inst:
        writer.record_instance(i, image_id, labels.get(i.fruit_id) if i.class_name == "fruit" else None)
