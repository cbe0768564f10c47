"""Registry, `models list`, `train faster-rcnn` and `models publish` through click (own groups)."""
from __future__ import annotations

import json

import click
import pytest
from click.testing import CliRunner

from tomatovision.models import ModelError, available, get, info, model_class
from tomatovision.models import weights as W
from tomatovision.models.base import Model


def test_registry():
    assert available() == ["cr-threshold", "faster-rcnn", "mask-rcnn", "stem-seg", "two-stage", "unet-seg", "yolo-seg"]
    assert info("stem-seg")["classes"] == ["peduncle", "main_stem"] and info("two-stage")["status"] == "ready"
    for n in available():
        assert issubclass(model_class(n), Model) and model_class(n).name == n
    assert info("yolo-seg")["classes"] == ["fruit", "peduncle", "main_stem"]
    assert info("faster-rcnn")["classes"] == ["fruit"]
    with pytest.raises(ModelError, match="unknown model 'detr'; available"):
        get("detr")


def test_models_list_cli():
    from tomatovision.cli.models import models

    r = CliRunner().invoke(models, ["list"])
    assert r.exit_code == 0, r.output
    assert "cr-threshold" in r.output and "classes: fruit, peduncle, main_stem" in r.output
    rows = json.loads(CliRunner().invoke(models, ["list", "--json"]).output)
    assert [x["name"] for x in rows] == available() and rows[0]["status"] == "ready"


@pytest.fixture(scope="module")
def split_ds(tmp_path_factory):
    from tomatovision.synth.generator import generate

    root = tmp_path_factory.mktemp("pub") / "ds"
    generate(root, 3, seed=2, workers=1, progress=False, splits={"train": 0.34, "val": 0.33, "test": 0.33})
    return root


def test_train_cli_then_publish(split_ds, tmp_path, monkeypatch):
    from tomatovision.cli.models import models
    from tomatovision.cli.train import train

    monkeypatch.setenv("TOMATOVISION_WEIGHTS", str(tmp_path / "weights"))
    grp = click.Group(commands={"train": train, "models": models})
    out = tmp_path / "run"
    r = CliRunner().invoke(grp, ["train", "faster-rcnn", "--data", str(split_ds), "--epochs", "1", "--imgsz", "64",
                                 "--batch", "2", "--out", str(out), "--no-progress"])
    assert r.exit_code == 0, r.output
    assert (out / "model.pt").is_file() and "wrote" in r.output
    r = CliRunner().invoke(grp, ["models", "publish", "faster-rcnn", str(out / "model.pt"), "--name", "t1",
                                 "--data", str(split_ds)])
    assert r.exit_code == 0, r.output
    (e,) = W.read_manifest()
    assert e["name"] == "t1" and e["sha256"] == W.sha256(tmp_path / "weights" / "t1.pt")
    assert e["classes"] == ["fruit"] and e["input_size"] == 64 and e["default"]
    assert e["dataset"]["split"] == "train" and "train faster-rcnn" in e["command"]
    assert e["dataset"]["card"] == str(split_ds) and e["evaluated_on"]["card"] == str(split_ds)
    assert e["evaluated_on"]["metrics_split"] == "test" and e["init_weights"] is None
    assert e["metrics"]["test"]["split"] == "test" and "AP50" in e["metrics"]["test"]["bbox"]
    # a fine-tune from it: the entry keeps the first stage's file, data and command
    r = CliRunner().invoke(grp, ["train", "faster-rcnn", "--data", str(split_ds), "--epochs", "1", "--imgsz", "64",
                                 "--batch", "2", "--weights", str(out / "model.pt"), "--out", str(tmp_path / "ft"),
                                 "--no-progress"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(grp, ["models", "publish", "faster-rcnn", str(tmp_path / "ft" / "model.pt"), "--name",
                                 "t2", "--data", str(split_ds), "--no-default"])
    assert r.exit_code == 0, r.output
    e2 = next(x for x in W.read_manifest() if x["name"] == "t2")
    stage = e2["init_weights"]
    assert stage["sha256"] == W.sha256(out / "model.pt") and stage["dataset"] == str(split_ds)
    assert "train faster-rcnn" in stage["command"] and "--weights" not in stage["command"]
    assert "--weights" in e2["command"] and stage["init_weights"] is None
    assert e2["train_time_total_s"] == pytest.approx(e2["train_time_s"] + stage["train_time_s"], abs=0.2)
    m = get("faster-rcnn")
    assert m.score_threshold == e["score_threshold"]
    assert info("faster-rcnn")["status"] == "ready" and info("faster-rcnn")["weights"] == "t1.pt"
    r = CliRunner().invoke(grp, ["train", "faster-rcnn", "--data", str(tmp_path / "nope"), "--out",
                                 str(tmp_path / "new")])
    assert r.exit_code != 0 and "no such folder: " in r.output
    before = W.sha256(out / "model.pt")  # an earlier run is kept unless --resume / --overwrite
    r = CliRunner().invoke(grp, ["train", "faster-rcnn", "--data", str(split_ds), "--epochs", "1", "--out", str(out)])
    assert r.exit_code == 2 and "holds an earlier run" in r.output and W.sha256(out / "model.pt") == before


def test_init_stage_reads_a_recorded_file_dict(tmp_path):
    from tomatovision.training.publish import init_stage

    p = tmp_path / "init.pt"
    p.write_bytes(b"x")
    assert init_stage({"file": str(p), "sha256": "ignored"})["sha256"] == W.sha256(p)
    assert init_stage(None) is None and init_stage({"file": None}) is None
