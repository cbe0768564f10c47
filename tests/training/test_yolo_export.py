"""The ultralytics export behind `train yolo-seg`: train split of --data, val split of --val-data."""
from __future__ import annotations

import yaml

from tomatovision.synth.generator import generate
from tomatovision.training.yolo_seg import export


def test_val_split_from_another_dataset(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    generate(a, 3, seed=1, workers=1, progress=False, splits={"train": 1.0})
    generate(b, 4, seed=2, workers=1, progress=False, splits={"train": 0.5, "val": 0.5})
    spec = yaml.safe_load(export(a, tmp_path / "y", val_data=b).read_text())
    assert spec["train"] == "images/train" and spec["val"] == "images/val"
    assert spec["names"] == {0: "fruit", 1: "peduncle", 2: "main_stem"}
    root = tmp_path / "y"
    assert len(list((root / "images" / "train").iterdir())) == 3
    assert len(list((root / "images" / "val").iterdir())) == 2
    assert len(list((root / "labels" / "val").glob("*.txt"))) == 2
    # one dataset: its own train and val splits
    spec = yaml.safe_load(export(b, tmp_path / "z").read_text())
    assert len(list((tmp_path / "z" / "images" / "val").iterdir())) == 2
