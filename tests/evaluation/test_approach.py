"""Approach evaluation end to end on a generated dataset: protocol, metrics.json, per_fruit.csv, plots."""
import json

import cv2
import numpy as np
import pandas as pd
import pytest

from tomatovision.data import load
from tomatovision.evaluation import ApproachEvaluator, evaluate_approach

from . import small_dataset


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    path = small_dataset(tmp_path_factory)
    out = tmp_path_factory.mktemp("approach")
    res = evaluate_approach(path, split=None, out=out, n_resamples=500,
                            methods=("ellipse", "ellipse-depth", "sweep-3d"))
    return path, out, res


def test_protocol_scores_visible_directional_fruits_and_reports_blocked_apart(result):
    path, _, res = result
    labels = [lab for _, lab in load(path).fruit_labels()]
    visible = [lab for lab in labels if lab.visible_fraction >= 0.5]
    scored = sorted(lab.fruit_id for lab in visible if lab.approach != "blocked")
    blocked = sorted(lab.fruit_id for lab in visible if lab.approach == "blocked")
    assert sorted(res.per_fruit["fruit_id"]) == scored
    assert sorted(res.blocked["fruit_id"]) == blocked
    p = res.metrics["protocol"]
    assert p["n_fruits"] == len(labels) and p["n_excluded"] == len(labels) - len(visible)
    assert p["n_scored"] == len(scored) and p["n_blocked"] == len(blocked)
    assert p["excluded_by_rule"] == {"visible_fraction<0.5": len(labels) - len(visible)}
    assert sum(res.metrics["methods"]["ellipse"]["blocked_predicted"].values()) == len(blocked)


def test_accuracies_match_the_per_fruit_table(result):
    _, out, res = result
    df = pd.read_csv(out / "per_fruit.csv")
    assert len(df) == res.metrics["protocol"]["n_scored"] > 0
    for m in ("ellipse", "ellipse-depth"):
        mm = res.metrics["methods"][m]
        correct = (df[f"{m}.pred"] == df["label"]) & df[f"{m}.ok"]
        assert (correct == df[f"{m}.correct"]).all()
        cats = []
        for c in ("I", "II", "III"):
            sel = df["category"] == c
            assert mm["n"][c] == sel.sum()
            if sel.any():
                assert mm["accuracy"][c] == pytest.approx(correct[sel].mean())
                cats.append(correct[sel].mean())
                lo, hi = mm["ci95"][c] or (mm["accuracy"][c],) * 2
                assert 0.0 <= lo <= mm["accuracy"][c] <= hi <= 1.0
        assert mm["accuracy"]["mean"] == pytest.approx(np.mean(cats))
        assert mm["accuracy"]["overall"] == pytest.approx(correct.mean())
        assert mm["n"]["overall"] == len(df)
        mat = np.array(mm["confusion"]["matrix"])
        assert mat.shape == (3, 4) and mat.sum() == len(df) and np.trace(mat[:, :3]) == correct.sum()
        assert mm["failure_rate"] == pytest.approx(1 - df[f"{m}.ok"].mean())
    primary = res.metrics["primary"]
    assert primary == ("sweep-3d" if "sweep-3d" in res.metrics["methods"] else "ellipse-depth")
    assert res.metrics["accuracy"] == res.metrics["methods"][primary]["accuracy"]


def test_metrics_json_keys_paper_column_and_no_nan(result):
    _, out, res = result
    text = (out / "metrics.json").read_text()
    assert "NaN" not in text
    m = json.loads(text)
    for k in ("I", "II", "III", "mean", "overall"):
        assert k in m["accuracy"] and k in m["ci95"] and k in m["n"]
    assert m["confusion"]["rows_truth"] == ["left", "front", "right"]
    assert m["paper"]["accuracy"] == {"I": 0.8, "II": 0.6, "III": 0.933, "mean": 0.777}
    assert m["bootstrap"]["n_resamples"] == 500 and m["masks"] == "gt"
    flat = res.flat()
    assert flat["approach"]["methods/ellipse/accuracy/overall"] == m["methods"]["ellipse"]["accuracy"]["overall"]
    s = str(res)
    assert "paper Table 2" in s and "0.777" in s and "ellipse-depth" in s


def test_plots_are_written_as_png(result):
    _, out, _ = result
    for name in ("confusion", "accuracy_by_category", "accuracy_vs_distance", "gallery_ellipse",
                 "gallery_ellipse-depth"):
        img = cv2.imread(str(out / f"{name}.png"))
        assert img is not None and img.shape[0] > 100 and img.shape[1] > 100, name


def test_evaluator_interface_reset_process_evaluate(result):
    path, _, res = result
    ds = load(path)
    ev = ApproachEvaluator(("ellipse",), n_resamples=200)
    for s in ds:
        ev.process(s)
    first = ev.evaluate()
    overall = res.metrics["methods"]["ellipse"]["accuracy"]["overall"]
    assert first["approach"]["accuracy/overall"] == pytest.approx(overall)
    ev.reset()
    assert ev.n_frames == 0 and not ev.rows
    ev.process(ds[0])
    assert ev.result().metrics["n_frames"] == 1
    with pytest.raises(ValueError, match="approach methods"):
        ApproachEvaluator(("nope",))


def test_a_crop_too_small_for_e_out_falls_back_to_the_full_frame(result, monkeypatch):
    import tomatovision.evaluation.approach as approach_mod

    path, _, res = result
    tight = approach_mod.fruit_crop
    monkeypatch.setattr(approach_mod, "fruit_crop", lambda frame, bbox: tight(frame, bbox, grow=0.0, pad=1))
    again = approach_mod.ApproachEvaluator(res.metrics["methods"].keys(), n_resamples=200)
    ds = load(path)
    for s in ds:
        again.process(s)
    df = again.result().per_fruit
    cols = [c for c in res.per_fruit.columns if c.endswith((".pred", ".rule", ".n_in", ".n_left", ".n_right"))]
    assert (df[cols].to_numpy() == res.per_fruit[cols].to_numpy()).all()


def test_default_methods_leave_out_ellipse_depth():
    from tomatovision.evaluation.approach import DEFAULT_METHODS, available_methods

    assert ApproachEvaluator().methods == DEFAULT_METHODS == ("ellipse", "sweep-3d")
    assert "ellipse-depth" in available_methods()  # still there by name, for predicted masks
