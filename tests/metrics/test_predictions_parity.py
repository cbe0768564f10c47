"""The CLI's COCO figures equal plain pycocotools on the predictions.json it writes, once catIds names the
classes the model predicts (docs/models.md "Scoring predictions.json with plain pycocotools")."""
from __future__ import annotations

import contextlib
import io
import json

import pytest
from click.testing import CliRunner
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from tomatovision.cli import main
from tomatovision.data import load
from tomatovision.synth.cards import build_card


def test_predictions_json_scored_by_pycocotools_gives_the_cli_figures(tmp_path):
    path, _ = build_card("tomato-synth-ci", progress=False)
    out = tmp_path / "det"
    res = CliRunner().invoke(main, ["evaluate", "detection", "--data", str(path), "--model", "faster-rcnn",
                                    "--limit", "6", "--out", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    ds = load(path).split("test")
    gt = COCO()
    gt.dataset = {**ds.coco_dict(), "images": [dict(r) for r in ds.images[:6]]}
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes(str(out / "predictions.json"))
        stats = {}
        for cats in (None, [1]):
            ev = COCOeval(gt, dt, "bbox")
            if cats:
                ev.params.catIds = cats
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
            stats[str(cats)] = ev.stats
    fruit = m["bbox"]["per_class"]["fruit"]
    assert stats["[1]"][0] == pytest.approx(fruit["AP"], abs=1e-6)
    assert stats["[1]"][1] == pytest.approx(fruit["AP50"], abs=1e-6)
    assert stats["None"][1] < fruit["AP50"]  # all five categories: diluted by the ones never predicted
