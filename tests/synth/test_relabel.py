"""Relabelling a generated dataset under another label protocol (synth/relabel.py)."""
from __future__ import annotations

import json
from collections import Counter

import pytest

from tomatovision.data import load
from tomatovision.synth.generator import generate
from tomatovision.synth.relabel import approach_labels


@pytest.fixture(scope="module")
def ds30(tmp_path_factory):
    out = tmp_path_factory.mktemp("relabel") / "ds"
    generate(out, 3, seed=11, workers=1, progress=False, label_protocol={"ee_radius_m": 0.03})
    return out


def test_rebuilt_scenes_reproduce_the_stored_labels_exactly(ds30):
    ds = load(ds30)
    info = json.loads((ds30 / "annotations.json").read_text())["info"]
    assert info["label_protocol"] == {"ee_radius_m": 0.03, "sweep_length_m": 0.25}
    n = 0
    for s in ds:
        labs = approach_labels(info, s.image_id, [f.fruit_id for f in s.fruits], info["label_protocol"])
        assert labs == {f.fruit_id: f.approach for f in s.fruits}
        n += len(labs)
    assert n > 5


def test_a_wider_end_effector_frees_fewer_fronts(ds30):
    info = json.loads((ds30 / "annotations.json").read_text())["info"]
    mix = {}
    for r in (0.01, 0.10):
        c = Counter()
        for s in load(ds30):
            c.update(approach_labels(info, s.image_id, [f.fruit_id for f in s.fruits], {"ee_radius_m": r}).values())
        mix[r] = c
    assert mix[0.10]["front"] < mix[0.01]["front"]
    assert mix[0.10]["blocked"] > mix[0.01]["blocked"]


def test_other_datasets_and_bad_protocols_are_refused(ds30):
    with pytest.raises(ValueError, match="tomatovision.synth"):
        approach_labels({"generator": "someone else"}, 1, [100], {})
    info = json.loads((ds30 / "annotations.json").read_text())["info"]
    with pytest.raises(ValueError, match="ee_radius_m"):
        approach_labels(info, 1, [100], {"ee_radius_m": 0.0})
    with pytest.raises(ValueError, match="not a fruit"):
        approach_labels(info, 1, [199], {})
