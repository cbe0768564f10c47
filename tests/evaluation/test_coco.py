"""evaluate_model end to end (cr-threshold on a small synthetic set): files, fields, pycocotools agreement,
an RGB-only fruit-only COCO dataset, and the click commands."""
from __future__ import annotations

import json

import click
import pytest
from click.testing import CliRunner

from tomatovision.metrics.coco import coco_evaluate
from tomatovision.evaluation.coco import evaluate_model
from tomatovision.models import get
from tomatovision.synth.generator import generate


@pytest.fixture(scope="module")
def synth_ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("ev") / "ds"
    generate(root, 4, seed=1, workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def result(synth_ds, tmp_path_factory):
    out = tmp_path_factory.mktemp("ev-out")
    return evaluate_model(get("cr-threshold"), synth_ds, "all", out, progress=False), out


def test_files_and_fields(result, synth_ds):
    m, out = result
    disk = json.loads((out / "metrics.json").read_text())
    assert disk["bbox"]["AP50"] == m["bbox"]["AP50"]
    for t in ("bbox", "segm"):
        assert {"AP", "AP50", "AP75", "per_class", "per_size"} <= disk[t].keys()
        assert {"AP", "AP50"} <= disk[t]["per_class"]["fruit"].keys()
        assert 0.0 <= disk[t]["AP50"] <= 1.0
    for png in ("pr_curves.png", "confidence_curves.png", "confusion.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG", png
    assert disk["files"]["confusion"] == "confusion.png"
    op = m["operating_point"]["all"]
    assert op["tp"] + op["fn"] == m["segm"]["n_gt"] and op["tp"] > 0
    assert set(m["fruit_by_ripeness"]) <= {"red", "orange", "green"} and "red" in m["fruit_by_ripeness"]
    assert m["operating_point"]["fruit_recall_by_ripeness"]["green"]["recall"] <= 0.2  # green: expected misses
    by_vis = m["operating_point"]["fruit_recall_by_visibility"]
    assert set(by_vis) <= {"0.00-0.25", "0.25-0.50", "0.50-0.75", "0.75-1.00"}
    assert sum(v["n_gt"] for v in by_vis.values()) == m["operating_point"]["per_class"]["fruit"]["n_gt"]
    assert m["latency_ms"]["median"] > 0 and m["latency_ms"]["n"] == 4
    assert "NaN" not in (out / "metrics.json").read_text()


def test_predictions_json_scores_with_pycocotools(result, synth_ds):
    m, out = result
    preds = json.loads((out / "predictions.json").read_text())
    gt = json.loads((synth_ds / "annotations.json").read_text())
    fruit_id = next(c["id"] for c in gt["categories"] if c["name"] == "fruit")
    assert preds and {p["category_id"] for p in preds} == {fruit_id}
    for t in ("bbox", "segm"):
        ref = coco_evaluate(gt, preds, t, cat_ids=[fruit_id], backend="pycocotools")
        assert ref["AP"] == pytest.approx(m[t]["AP"], abs=1e-6)
        assert ref["AP50"] == pytest.approx(m[t]["AP50"], abs=1e-6)


def test_rgb_only_fruit_only_coco(synth_ds, tmp_path):
    gt = json.loads((synth_ds / "annotations.json").read_text())
    fruit_id = 7  # a foreign id, to check the results use the dataset's own ids
    old = next(c["id"] for c in gt["categories"] if c["name"] == "fruit")
    doc = {"images": [{k: r[k] for k in ("id", "file_name", "width", "height")} for r in gt["images"]],
           "categories": [{"id": fruit_id, "name": "fruit"}],
           "annotations": [{k: a[k] for k in ("id", "image_id", "bbox", "area", "iscrowd", "segmentation")}
                           | {"category_id": fruit_id} for a in gt["annotations"] if a["category_id"] == old],
           "info": {"image_root": str(synth_ds)}}
    (tmp_path / "coco").mkdir()
    (tmp_path / "coco" / "annotations.json").write_text(json.dumps(doc))
    m = evaluate_model(get("cr-threshold"), tmp_path / "coco", "all", tmp_path / "out", progress=False)
    preds = json.loads((tmp_path / "out" / "predictions.json").read_text())
    assert {p["category_id"] for p in preds} == {fruit_id}
    assert "fruit_by_ripeness" not in m and m["segm"]["per_class"]["fruit"]["AP50"] is not None
    assert m["operating_point"]["fruit_recall_by_visibility"] == {}  # no 3D labels: no visibility
    from tomatovision.data import DatasetError
    with pytest.raises(DatasetError, match="no splits"):
        evaluate_model(get("cr-threshold"), tmp_path / "coco", "test", None, progress=False)


def test_cli_commands(synth_ds, tmp_path):
    from tomatovision.cli.evaluate_models import detection, segmentation

    grp = click.Group(commands={"segmentation": segmentation, "detection": detection})
    r = CliRunner().invoke(grp, ["detection", "--data", str(synth_ds), "--split", "all", "--model", "cr-threshold",
                                 "--out", str(tmp_path / "o"), "--no-progress", "--max-images", "2"])
    assert r.exit_code == 0, r.output
    assert "bbox: AP" in r.output and (tmp_path / "o" / "metrics.json").is_file()
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["operating_point"]["iou_type"] == "bbox"
    r = CliRunner().invoke(grp, ["segmentation", "--data", str(synth_ds), "--model", "nope",
                                 "--out", str(tmp_path / "p")])
    assert r.exit_code != 0 and "unknown model 'nope'" in r.output


@pytest.mark.parametrize("f, label", [(0.0, "0.00-0.25"), (0.2499, "0.00-0.25"), (0.25, "0.25-0.50"),
                                      (0.74, "0.50-0.75"), (0.75, "0.75-1.00"), (1.0, "0.75-1.00")])
def test_visibility_bins(f, label):
    from tomatovision.evaluation.coco import visibility_bin

    assert visibility_bin(f) == label


def test_one_threshold_in_metrics(synth_ds):
    """The operating threshold is worked out once (engine.options.operating_threshold): a caller's threshold
    is the one the model, the operating point and the confusion matrix report (issue 24: 0.5 beside 0.3)."""
    m = evaluate_model(get("cr-threshold"), synth_ds, "all", None, progress=False, threshold=0.3, plots=False)
    assert m["model"]["score_threshold"] == m["operating_point"]["threshold"] == m["confusion"]["threshold"] == 0.3
    assert m["model"]["score_threshold_source"] == "--score-threshold"
    own = evaluate_model(get("cr-threshold"), synth_ds, "all", None, progress=False, plots=False)
    assert own["model"]["score_threshold"] == own["operating_point"]["threshold"] != 0.3
