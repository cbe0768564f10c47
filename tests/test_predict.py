"""``tomatovision predict``: a model and the estimators on an unlabelled recording (imported from a bag), on
RGB-only photos, in parallel, and its refusals."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner

from tomatovision.cli import main

pytest.importorskip("rosbags")

from tests.chain.recording import write_frames_bag  # noqa: E402


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """An imported 3-frame recording (no labels) and the generator's true fruit centres per frame."""
    from tomatovision.synth.generator import make_frame

    root = tmp_path_factory.mktemp("rec")
    made = [make_frame(5, k, "d435", k + 1) for k in range(3)]
    write_frames_bag(root / "rec.bag", [m[0] for m in made])
    r = CliRunner().invoke(main, ["dataset", "import", "bag", str(root / "rec.bag"), "--out", str(root / "ds")])
    assert r.exit_code == 0, r.output
    centres = {k + 1: np.array([f.center for f in m[2]]) for k, m in enumerate(made)}
    return root / "ds", centres


def _predict(*args):
    return CliRunner().invoke(main, ["predict", *map(str, args), "--no-progress"])


def test_predict_on_an_unlabelled_recording(recording, tmp_path):
    ds, centres = recording
    out = tmp_path / "pred"
    r = _predict(ds, "--model", "cr-threshold", "--out", out)
    assert r.exit_code == 0, r.output
    fruits = json.loads((out / "fruits.json").read_text())
    rows = list(csv.DictReader((out / "fruits.csv").open()))
    coco = json.loads((out / "predictions.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert len(fruits) == len(rows) == summary["fruits"] >= 4 and summary["frames"] == 3
    assert sorted(p.name for p in (out / "overlays").iterdir()) == [f"rgb__00000{k}.jpg" for k in (1, 2, 3)]
    assert {c["image_id"] for c in coco} <= {1, 2, 3} and all(c["category_id"] == 1 for c in coco)
    # the estimated centres are those of real fruits: half within 1 cm of a generator's centre, all within 3 cm
    errs = []
    for f in fruits:
        assert f["label_source"] == "estimated" and f["reasons"]["position"] is None, f
        errs.append(np.linalg.norm(centres[f["image_id"]] - np.array(f["center_m"]), axis=1).min())
    assert np.median(errs) < 0.01 and max(errs) < 0.03, errs
    # cr-threshold predicts no stems: the approach is refused, with the reason, in the JSON and the CSV
    assert all(f["approach"] is None and "no peduncle or main stem" in f["reasons"]["approach"] for f in fruits)
    assert rows[0]["approach"] == "" and "no peduncle" in rows[0]["approach_reason"]
    assert float(rows[0]["center_z_m"]) == pytest.approx(fruits[0]["center_m"][2])
    assert "approach: estimated for 0 of" in r.output and f"review {ds} --predictions" in r.output
    # the COCO results file is one `evaluate` and `review` read back
    from tomatovision.data import load
    from tomatovision.models.predictions import PredictionsFile

    d = load(ds)
    pf = PredictionsFile(out / "predictions.json", d.cat_names)
    assert sum(len(pf.predict(d.sample(rec).frame)) for rec in d.images) == len(coco)


def test_predict_with_stems_estimates_the_approach(recording, tmp_path):
    ds, _ = recording
    r = _predict(ds, "--model", "two-stage", "--limit", 1, "--score-threshold", 0.5, "--out", tmp_path / "p")
    assert r.exit_code == 0, r.output
    fruits = json.loads((tmp_path / "p" / "fruits.json").read_text())
    assert fruits and sum(f["approach"] in ("left", "front", "right") for f in fruits) >= 0.8 * len(fruits)
    assert all(f["score"] >= 0.5 for f in fruits)


def test_workers_give_the_serial_table(recording, tmp_path):
    ds, _ = recording
    for name, extra in (("a", []), ("b", ["--workers", 2])):
        assert _predict(ds, "--model", "cr-threshold", "--no-overlays", "--out", tmp_path / name, *extra).exit_code == 0
    a, b = ((tmp_path / n / "fruits.json").read_text() for n in "ab")
    assert a == b and not (tmp_path / "a" / "overlays").exists()


def test_rgb_only_photos_get_fruits_and_say_why_no_3d(tmp_path):
    from tomatovision.paths import REPO

    r = _predict(REPO / "datasets" / "tomato-real-v1-test", "--model", "cr-threshold", "--limit", 2,
                 "--out", tmp_path / "p")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "p" / "summary.json").read_text())
    fruits = json.loads((tmp_path / "p" / "fruits.json").read_text())
    assert s["rgb_only"] and "RGB only" in r.output and fruits
    assert all(f["center_m"] is None and "no depth" in f["reasons"]["position"] for f in fruits)


def test_refusals(recording, tmp_path):
    ds, _ = recording
    r = _predict(ds, "--model", "no-such-model", "--out", tmp_path / "x")
    assert r.exit_code == 2 and "--model" in r.output and "no-such-model" in r.output
    assert not (tmp_path / "x").exists()
    r = _predict(ds, "--model", "preds.json", "--out", tmp_path / "x")
    assert r.exit_code == 2 and "review DATA --predictions" in r.output
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "mine.txt").write_text("keep")
    r = _predict(ds, "--model", "cr-threshold", "--out", tmp_path / "full")
    assert r.exit_code == 2 and "not empty" in r.output and (tmp_path / "full" / "mine.txt").read_text() == "keep"
    r = _predict(tmp_path / "nowhere", "--model", "cr-threshold", "--out", tmp_path / "y")
    assert r.exit_code == 1 and "nowhere" in r.output
    r = _predict(ds, "--model", "cr-threshold", "--address", "1.2.3.4:6379", "--out", tmp_path / "y")
    assert r.exit_code == 2 and "--engine ray" in r.output
