"""Shared fixtures: a tiny 2-image RGB-D dataset written with DatasetWriter (ray-traced spheres)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import os

import numpy as np
import pytest
from hypothesis import settings

# Property-based tests: `make test` runs the derandomized "ci" profile (the same examples every run, so the
# verdict never changes between runs or clones; a failure prints its reproducer); `make fuzz` runs "fuzz"
# (fresh random examples, 5 000 per test) to explore. HYPOTHESIS_PROFILE picks one.
settings.register_profile("ci", derandomize=True, max_examples=200, deadline=None, database=None,
                          print_blob=True)
settings.register_profile("fuzz", derandomize=False, max_examples=5000, deadline=None, database=None,
                          print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

from tomatovision.camera import CameraIntrinsics
from tomatovision.frame import RGBDFrame
from tomatovision.instances import Instance, Instances
from tomatovision.labels import FruitLabel

TINY_W, TINY_H = 96, 72
BACKGROUND_Z = 0.9  # metres; the top-left 8x8 corner is a depth hole (0)


def tiny_intrinsics(depth_scale: float = 1e-4) -> CameraIntrinsics:
    return CameraIntrinsics(100.0, 100.0, 47.5, 35.5, TINY_W, TINY_H, depth_scale, "tiny")


def sphere_depth(intr: CameraIntrinsics, center, radius: float) -> np.ndarray:
    """z (m) of the first ray-sphere intersection per pixel, 0 where the ray misses the sphere."""
    d = intr.rays().astype(np.float64)  # (H, W, 3) with d_z = 1, so the ray parameter t is z
    c = np.asarray(center, float)
    a = (d * d).sum(-1)
    b = (d * c).sum(-1)
    disc = b * b - a * (c @ c - radius * radius)
    z = np.zeros(disc.shape)
    hit = disc >= 0
    z[hit] = (b[hit] - np.sqrt(disc[hit])) / a[hit]
    return z


@dataclass
class FruitSpec:
    fruit_id: int
    center: tuple[float, float, float]
    radius: float
    approach: str
    category: str
    ripeness: str = "red"
    peduncle: bool = False


@dataclass
class TinySample:
    frame: RGBDFrame
    instances: Instances
    fruits: list[FruitLabel]
    split: str


@dataclass
class TinyDataset:
    root: Path
    samples: list[TinySample] = field(default_factory=list)

    @property
    def annotations(self) -> Path:
        return self.root / "annotations.json"

    def doc(self) -> dict:
        return json.loads(self.annotations.read_text())

    def write_doc(self, doc: dict) -> None:
        self.annotations.write_text(json.dumps(doc))


# image 1 (train): a front / I fruit with a peduncle and a left / II fruit; image 2 (val): a blocked / III
# fruit with a peduncle, plus a main stem. Fruit radii are about 10 px.
TINY_SCENES = [
    ("train", [FruitSpec(1, (-0.08, 0.0, 0.35), 0.035, "front", "I", "red", peduncle=True),
               FruitSpec(2, (0.07, 0.02, 0.42), 0.04, "left", "II", "green")]),
    ("val", [FruitSpec(3, (0.0, 0.01, 0.30), 0.032, "blocked", "III", "turning", peduncle=True)]),
]
COLOURS = {"red": (200, 30, 30), "green": (90, 160, 40), "turning": (210, 120, 40)}


def _scene(intr: CameraIntrinsics, specs: list[FruitSpec], stem: bool, seed: int):
    """Z-buffered spheres, then peduncle bars and a stem drawn on top; masks are the visible pixels."""
    rng = np.random.default_rng(seed)
    h, w = intr.height, intr.width
    rgb = np.clip(np.array([40, 110, 50]) + rng.integers(-10, 11, (h, w, 3)), 0, 255).astype(np.uint8)
    depth = np.full((h, w), BACKGROUND_Z)
    owner = np.zeros((h, w), int)  # 0 background, k + 1 object k
    objects: list[tuple[str, int | None]] = []
    silhouettes = {}
    for s in specs:
        z = sphere_depth(intr, s.center, s.radius)
        silhouettes[s.fruit_id] = int((z > 0).sum())
        near = (z > 0) & (z < depth)
        depth[near] = z[near]
        objects.append(("fruit", s.fruit_id))
        owner[near] = len(objects)
        rgb[near] = COLOURS[s.ripeness]
    for s in specs:
        if s.peduncle:  # a short 2-px-wide vertical bar just above the fruit's silhouette
            c = np.asarray(s.center)
            u, v = intr.project(c - np.array([0.0, s.radius * 1.1, 0.0]))
            pm = np.zeros((h, w), bool)
            pm[int(v) - 6:int(v), int(u) - 1:int(u) + 1] = True
            depth[pm] = c[2]
            objects.append(("peduncle", s.fruit_id))
            owner[pm] = len(objects)
            rgb[pm] = (120, 150, 60)
    if stem:
        sm = np.zeros((h, w), bool)
        sm[:, 54:57] = True  # in front of fruit 3, hiding a vertical band of it
        depth[sm] = 0.25
        objects.append(("main_stem", None))
        owner[sm] = len(objects)
        rgb[sm] = (60, 120, 40)
    depth[:8, :8] = 0.0
    inst = Instances(image_size=(h, w))
    for k, (cls, fid) in enumerate(objects):
        attrs = {"ripeness": next(s.ripeness for s in specs if s.fruit_id == fid)} if cls == "fruit" else {}
        inst.append(Instance.from_mask(cls, owner == k + 1, fruit_id=fid, attributes=attrs))
    labels = []
    for s in specs:
        c = np.asarray(s.center)
        visible = float((owner == 1 + objects.index(("fruit", s.fruit_id))).sum()) / silhouettes[s.fruit_id]
        labels.append(FruitLabel(
            s.fruit_id, tuple(float(x) for x in c), (s.radius,) * 3, (0.0, 1.0, 0.0), 0.0, 0.0, s.approach,
            s.category, round(visible, 4), float(np.linalg.norm(c)), s.radius, "round", s.ripeness,
            {"front": 0.1, "left": 0.05, "right": 0.0}, {"I": 30.0, "II": 90.0, "III": 150.0}[s.category]))
    return RGBDFrame(rgb, depth.astype(np.float32), intr, 0), inst, labels


def write_tiny_dataset(root: Path, depth_scale: float = 1e-4) -> TinyDataset:
    """Write the 2-image tiny dataset to ``root`` and return what was written."""
    from tomatovision.data import DatasetWriter

    intr = tiny_intrinsics(depth_scale)
    writer = DatasetWriter(root, info={"name": "tiny"})
    out = TinyDataset(Path(root))
    for k, (split, specs) in enumerate(TINY_SCENES):
        frame, inst, labels = _scene(intr, specs, stem=(k == 1), seed=k)
        frame.frame_id = writer.add(frame, inst, labels, split=split)
        out.samples.append(TinySample(frame, inst, labels, split))
    writer.close()
    return out


@pytest.fixture
def tiny_dataset(tmp_path):
    """Factory: ``tiny_dataset(name="tiny", depth_scale=1e-4) -> TinyDataset`` under tmp_path."""

    def make(name: str = "tiny", depth_scale: float = 1e-4) -> TinyDataset:
        return write_tiny_dataset(tmp_path / name, depth_scale)

    return make
