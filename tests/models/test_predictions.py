"""Scoring another tool's COCO results file (models/predictions.py): identical to scoring the model itself,
foreign category ids mapped with --classes, and every malformed field named."""
from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from pycocotools import mask as mask_utils

from tomatovision.cli import main
from tomatovision.data import DatasetError, load
from tomatovision.engine.options import MaskSource
from tomatovision.evaluation import ApproachEvaluator, PositionEvaluator, run
from tomatovision.metrics.coco import results_from_instances
from tomatovision.models import get
from tomatovision.models.predictions import PredictionsFile, parse_classes
from tomatovision.synth.generator import generate


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("pred") / "ds"
    generate(out, 4, seed=5, workers=1, progress=False, splits={"test": 1.0})
    return out


@pytest.fixture(scope="module")
def preds(data, tmp_path_factory):
    """cr-threshold's predictions of every image, as the CLI writes them (dataset category ids)."""
    ds = load(data)
    cat = {v: k for k, v in ds.cat_names.items()}
    model = get("cr-threshold")
    recs = [r for s in ds for r in results_from_instances(s.image_id, model.predict(s.frame), cat)]
    path = tmp_path_factory.mktemp("p") / "predictions.json"
    path.write_text(json.dumps(recs))
    return path


def test_estimators_on_a_predictions_file_equal_the_model_itself(data, preds):
    evs = lambda: [ApproachEvaluator(("ellipse",), n_resamples=200), PositionEvaluator(("cap-mean",), ("mask", "box"),
                                                                                        n_resamples=200)]
    a = run(evs(), data, split="test", masks=MaskSource("cr-threshold", score_threshold=0.5))
    b = run(evs(), data, split="test", masks=MaskSource(str(preds), score_threshold=0.5))
    for x, y in zip(a, b):
        assert x.metrics["methods"] == y.metrics["methods"]
        cols = [c for c in x.per_fruit.columns if c not in ("match_score",)]
        assert x.per_fruit[cols].equals(y.per_fruit[cols])
        assert x.metrics["matching"] == y.metrics["matching"]


def test_segmentation_cli_on_a_predictions_file_equals_the_model(data, preds, tmp_path):
    r = CliRunner()
    a = r.invoke(main, ["evaluate", "segmentation", "--data", str(data), "--model", "cr-threshold", "--out",
                        str(tmp_path / "a"), "--no-progress"])
    b = r.invoke(main, ["evaluate", "segmentation", "--data", str(data), "--predictions", str(preds),
                        "--threshold", "0.5", "--out", str(tmp_path / "b"), "--no-progress"])
    assert a.exit_code == 0 and b.exit_code == 0, a.output + b.output
    ma, mb = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in "ab")
    for k in ("bbox", "segm", "operating_point", "confusion"):
        assert ma[k] == mb[k], k
    assert mb["model"]["name"] == "predictions:predictions.json"


def test_foreign_ids_polygons_and_boxes_with_a_class_map(data, tmp_path):
    ds = load(data)
    s = ds[0]
    fruit = s.instances.of_class("fruit")[0]
    m = np.asfortranarray(fruit.mask.astype(np.uint8))
    import cv2

    cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    poly = [c.reshape(-1).astype(float).tolist() for c in cs if len(c) >= 3]
    recs = [{"image_id": s.image_id, "category_id": 0, "score": 0.9, "segmentation": poly},  # ultralytics-like ids
            {"image_id": s.image_id, "category_id": 0, "score": 0.8, "bbox": list(fruit.bbox)},  # a box detection
            {"image_id": s.image_id, "category_id": 7, "score": 0.7, "bbox": [1, 1, 5, 5]}]  # unmapped: counted
    path = tmp_path / "foreign.json"
    path.write_text(json.dumps({"annotations": recs, "categories": [{"id": 0, "name": "tomato"}]}))
    for spec in ("0=fruit", "tomato=fruit"):
        p = PredictionsFile(path, ds.cat_names, parse_classes(spec))
        inst = p.predict(s.frame)
        assert [i.class_name for i in inst] == ["fruit", "fruit"] and p.skipped == {"7": 1}
        assert p.classes == ("fruit",)
        iou = mask_utils.iou([{**inst[0].rle, "counts": inst[0].rle["counts"].encode()}],
                             [{**fruit.rle, "counts": fruit.rle["counts"].encode()}], [0])[0][0]
        assert iou > 0.8  # the polygon traced from the mask
        assert inst[1].attributes == {"mask_from": "box"} and inst[1].mask.sum() >= fruit.mask.sum()
    with pytest.raises(DatasetError, match="no prediction maps to a class"):
        PredictionsFile(path, ds.cat_names)  # default map = the dataset's ids (1..5): 0 and 7 are not among them


BAD = [
    ("not json", "<json>"), (json.dumps({"x": 1}), "<json>"), (json.dumps([1]), r"\[0\]"),
    (json.dumps([{"image_id": "1", "category_id": 1, "score": 0.5, "bbox": [0, 0, 1, 1]}]), r"\[0\]\.image_id"),
    (json.dumps([{"image_id": 1, "category_id": 1, "score": 2, "bbox": [0, 0, 1, 1]}]), r"\[0\]\.score"),
    (json.dumps([{"image_id": 1, "category_id": 1, "score": 0.5}]), "segmentation .* or a bbox"),
    (json.dumps([{"image_id": 1, "category_id": 1, "score": 0.5, "bbox": [0, 0, -1, 1]}]), r"\[0\]\.bbox"),
    (json.dumps([{"image_id": 1, "category_id": 1, "score": 0.5, "segmentation": [[1, 2]]}]), r"\[0\]\.segmentation"),
]


@pytest.mark.parametrize("text,field", BAD)
def test_malformed_files_name_the_field(data, tmp_path, text, field):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(DatasetError, match=field) as e:
        PredictionsFile(path, load(data).cat_names)
    assert "bad.json" in str(e.value)


def test_wrong_size_and_foreign_images_are_refused(data, tmp_path):
    ds = load(data)
    path = tmp_path / "size.json"
    path.write_text(json.dumps([{"image_id": 1, "category_id": 1, "score": 0.9,
                                 "segmentation": {"size": [10, 10], "counts": "0:0"}}]))
    with pytest.raises(DatasetError, match=r"\[0\]\.segmentation\.size"):
        PredictionsFile(path, ds.cat_names).predict(ds[0].frame)
    path.write_text(json.dumps([{"image_id": 999, "category_id": 1, "score": 0.9, "bbox": [0, 0, 4, 4]}]))
    res = CliRunner().invoke(main, ["evaluate", "approach", "--data", str(data), "--masks", str(path),
                                    "--out", str(tmp_path / "o"), "--no-progress", "--no-plots"])
    assert res.exit_code == 1 and "no prediction names an image of this dataset" in res.output
    assert not (tmp_path / "o").exists()
    res = CliRunner().invoke(main, ["evaluate", "approach", "--data", str(data), "--classes", "0=fruit",
                                    "--out", str(tmp_path / "o"), "--no-progress"])
    assert res.exit_code == 2 and "--classes" in res.output
    res = CliRunner().invoke(main, ["evaluate", "detection", "--data", str(data), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "--model NAME or --predictions" in res.output
    with pytest.raises(ValueError, match="one of"):
        parse_classes("0=tomato")


def test_a_detectron2_style_boxes_file_scores_as_the_detector_itself(data, tmp_path):
    """0-based contiguous category ids, boxes only (detectron2's coco_instances_results.json of a box head)."""
    r = CliRunner()
    a = r.invoke(main, ["evaluate", "detection", "--data", str(data), "--model", "faster-rcnn", "--out",
                        str(tmp_path / "a"), "--no-progress", "--no-plots"])
    assert a.exit_code == 0, a.output
    recs = json.loads((tmp_path / "a" / "predictions.json").read_text())
    d2 = [{"image_id": x["image_id"], "category_id": 0, "bbox": x["bbox"], "score": x["score"]} for x in recs]
    (tmp_path / "d2.json").write_text(json.dumps(d2))
    ma = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = r.invoke(main, ["evaluate", "detection", "--data", str(data), "--predictions", str(tmp_path / "d2.json"),
                        "--classes", "0=fruit", "--score-threshold", str(ma["operating_point"]["threshold"]),
                        "--out", str(tmp_path / "b"), "--no-progress", "--no-plots"])
    assert b.exit_code == 0, b.output
    mb = json.loads((tmp_path / "b" / "metrics.json").read_text())
    for k in ("bbox", "segm", "operating_point", "confusion"):
        assert ma[k] == mb[k], k


def test_records_of_other_images_are_counted(data, preds, tmp_path):
    recs = json.loads(preds.read_text())
    recs.append({**recs[0], "image_id": 4242})  # an image that is not in the scored dataset
    path = tmp_path / "extra.json"
    path.write_text(json.dumps(recs))
    (res,) = run([ApproachEvaluator(("ellipse",), n_resamples=100)], data, split="test", masks=str(path))
    assert res.metrics["model"]["images_not_in_split"] == 1
    assert res.metrics["model"]["records"] == len(recs)
