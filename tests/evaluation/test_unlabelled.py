"""Issue 23: a dataset without labels (an imported recording) is refused by every evaluate command with the way
on (predict, review); a predictions file that matches no fruit scores the position estimators as failures."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.data import DatasetError
from tomatovision.evaluation import evaluate_position

WORDS = ("annotations.json", "no labels", "tomatovision predict", "--model M --out DIR", "tomatovision review")


def _imported_bag(tmp_path) -> Path:
    """A recording written with rosbags and imported with ``dataset import bag`` (no annotations)."""
    pytest.importorskip("rosbags")
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
    from test_bag_import import write_bag

    bag = write_bag(tmp_path / "rec.bag")
    r = CliRunner().invoke(main, ["dataset", "import", "bag", str(bag), "--out", str(tmp_path / "rec"),
                                  "--no-progress"])
    assert r.exit_code == 0, r.output
    return tmp_path / "rec"


def _no_annotations(tmp_path, tiny_dataset) -> Path:
    ds = tiny_dataset()
    doc = ds.doc()
    doc["annotations"] = []
    ds.write_doc(doc)
    return ds.root


COMMANDS = [
    ["approach"], ["pose", "--masks", "cr-threshold"], ["position", "--masks", "cr-threshold"],
    ["position", "--masks", "{p}"], ["segmentation", "--model", "cr-threshold"], ["detection", "--predictions", "{p}"],
]


@pytest.mark.parametrize("make", [_imported_bag, _no_annotations], ids=["bag", "no-annotations"])
def test_every_evaluate_command_refuses_a_dataset_without_labels(make, tmp_path, tiny_dataset):
    root = make(tmp_path) if make is _imported_bag else make(tmp_path, tiny_dataset)
    p = tmp_path / "p.json"
    p.write_text(json.dumps([{"image_id": 1, "category_id": 1, "bbox": [1, 1, 5, 5], "score": 0.9}]))
    for cmd in COMMANDS:
        args = ["evaluate", cmd[0], "--data", str(root), "--split", "all", *[a.format(p=p) for a in cmd[1:]],
                "--out", str(tmp_path / "out"), "--no-plots", "--no-progress"]
        r = CliRunner().invoke(main, args)
        assert r.exception is None or isinstance(r.exception, SystemExit), (cmd, r.exception)
        assert r.exit_code == 1, (cmd, r.output)
        for w in WORDS:
            assert w in r.output, (cmd, w, r.output)
        assert str(root / "annotations.json") in r.output and "Traceback" not in r.output
        assert not (tmp_path / "out").exists()


def test_the_api_refuses_it_too(tmp_path, tiny_dataset):
    root = _no_annotations(tmp_path, tiny_dataset)
    with pytest.raises(DatasetError, match="no labels"):
        evaluate_position(root, split=None)


def test_position_with_no_matched_fruit_scores_failures(tmp_path, tiny_dataset):
    root = tiny_dataset().root
    p = tmp_path / "p.json"  # one box in the depth-hole corner: it matches no fruit
    p.write_text(json.dumps([{"image_id": 1, "category_id": 1, "bbox": [0, 0, 5, 5], "score": 0.9}]))
    res = evaluate_position(root, split=None, masks=str(p), n_resamples=100)
    assert len(res.per_fruit) == 3
    for k, m in res.methods.items():
        assert m["failure_rate"] == 1.0 and m["n_ok"] == 0 and m["median_mm"] is None, k
        assert m["failure_reasons"] == {"no predicted fruit matched (IoU >= #)": 3}, k
    assert res.headline["best"] is None
    r = CliRunner().invoke(main, ["evaluate", "position", "--data", str(root), "--split", "all", "--masks", str(p),
                                  "--out", str(tmp_path / "o"), "--no-progress", "--resamples", "100"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "o" / "per_fruit.csv").is_file() and (tmp_path / "o" / "error_vs_distance.png").is_file()
