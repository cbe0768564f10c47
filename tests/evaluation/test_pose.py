"""Pose evaluation: the theta error's sign alignment, the protocol's exclusions, metrics and plots."""
import json

import cv2
import numpy as np
import pandas as pd
import pytest

from tomatovision.conventions import axial_diff_deg
from tomatovision.data import load
from tomatovision.evaluation import evaluate_pose
from tomatovision.evaluation.pose import theta_error
from tomatovision.evaluation.protocol import elongation

from . import small_dataset


def test_theta_error_flips_the_sign_when_the_lower_end_swapped():
    # same image direction: plain difference
    assert theta_error(10.0, 25.0, 5.0, 8.0) == (15.0, False)
    # a near-horizontal axis seen as phi = 88 while labelled -89: the "lower" ends differ, the axis points the
    # other way, so theta = +20 predicted is -20 in the label's orientation
    err, flipped = theta_error(20.0, -18.0, 88.0, -89.0)
    assert flipped and err == pytest.approx(2.0)
    assert axial_diff_deg(88.0, -89.0) == pytest.approx(3.0)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    path = small_dataset(tmp_path_factory, frames=6, seed=2)
    out = tmp_path_factory.mktemp("pose")
    return path, out, evaluate_pose(path, split=None, out=out, n_resamples=500)


def test_protocol_counts_each_rule(result):
    path, _, res = result
    labels = [lab for _, lab in load(path).fruit_labels()]
    p = res.metrics["protocol"]
    rules = p["excluded_by_rule"]
    assert rules["elongation<1.15"] == sum(elongation(lab) < 1.15 for lab in labels)
    assert rules["visible_fraction<0.9"] == sum(lab.visible_fraction < 0.9 for lab in labels)
    assert rules["|theta_deg|>60"] == sum(abs(lab.theta_deg) > 60 for lab in labels)
    keep = [lab.fruit_id for lab in labels if elongation(lab) >= 1.15 and lab.visible_fraction >= 0.9
            and abs(lab.theta_deg) <= 60]
    assert sorted(res.per_fruit["fruit_id"]) == sorted(keep) and p["n_scored"] == len(keep) > 0


def test_errors_and_statistics_match_the_table(result):
    _, out, res = result
    df = pd.read_csv(out / "per_fruit.csv")
    assert len(df) == res.metrics["protocol"]["n_scored"]
    for mode in ("metric", "eq7", "eq2-pixels", "spheroid", "conjugate"):
        ok = df[f"{mode}.ok"].astype(bool)
        g = df[ok]
        pe = [axial_diff_deg(a, b) for a, b in zip(g[f"{mode}.phi_pred"], g["phi_label"])]
        assert np.allclose(pe, g[f"{mode}.phi_err_deg"], atol=1e-3)
        mm = res.metrics["modes"][mode]
        assert mm["phi_mae_deg"] == pytest.approx(g[f"{mode}.phi_err_deg"].mean())
        assert mm["theta_median_deg"] == pytest.approx(g[f"{mode}.theta_err_deg"].median())
        assert mm["theta_p90_deg"] == pytest.approx(np.percentile(g[f"{mode}.theta_err_deg"], 90))
        assert 0 <= mm["phi_mae_deg"] <= 90 and mm["n"] == len(df) and mm["n_ok"] == ok.sum()
        lo, hi = mm["ci95"]["theta_mae_deg"]
        assert lo <= mm["theta_mae_deg"] <= hi
    # eq. (2) literally (metres over pixels) collapses theta toward 0: its gain is ~0
    assert abs(res.metrics["modes"]["eq2-pixels"]["theta_gain"]) < 0.05
    # the three paper modes share eq. (1)'s phi
    assert res.metrics["modes"]["metric"]["phi_mae_deg"] == res.metrics["modes"]["eq7"]["phi_mae_deg"]
    assert res.metrics["phi_mae_deg"] == res.metrics["modes"]["conjugate"]["phi_mae_deg"]  # the headline mode
    # ours recovers the tilt the paper's eq. (2) loses
    assert res.metrics["modes"]["conjugate"]["theta_gain"] > res.metrics["modes"]["metric"]["theta_gain"] + 0.3


def test_metrics_json_and_plots(result):
    _, out, res = result
    m = json.loads((out / "metrics.json").read_text())
    for k in ("phi_mae_deg", "theta_mae_deg", "phi_median_deg", "phi_p90_deg", "theta_median_deg", "theta_p90_deg"):
        assert isinstance(m[k], float) and k in m["ci95"]
    assert m["primary"] == "conjugate" and set(m["modes"]) == {"metric", "eq7", "eq2-pixels", "conjugate", "spheroid"}
    assert "theta MAE" in str(res)
    for name in ("error_histograms", "error_vs_distance", "gallery_metric", "gallery_conjugate", "gallery_spheroid"):
        img = cv2.imread(str(out / f"{name}.png"))
        assert img is not None and img.shape[0] > 100, name


def test_flip_share_per_mode(result):
    _, out, res = result
    df = pd.read_csv(out / "per_fruit.csv")
    m = json.loads((out / "metrics.json").read_text())
    for mode, mm in m["modes"].items():
        g = df[df[f"{mode}.ok"].astype(bool)]
        flips = (g[f"{mode}.phi_err_deg"] > 45).to_numpy()
        assert mm["flip_share"] == pytest.approx(flips.mean()) and mm["n_flips"] == flips.sum()
        lo, hi = mm["ci95"]["flip_share"]
        assert 0 <= lo <= mm["flip_share"] <= hi <= 1
    assert m["flip_share"] == m["modes"]["conjugate"]["flip_share"]
    assert "prolate/oblate flips" in str(res) and "phi error > 45 deg" in str(res)


def test_ground_truth_peduncles_reach_the_conjugate_estimator(tmp_path_factory):
    from tomatovision.evaluation.pose import PoseEvaluator
    from tomatovision.engine.frames import run

    path = small_dataset(tmp_path_factory, frames=6, seed=2)
    with_ped, without = run([PoseEvaluator(("conjugate",), n_resamples=200),
                             PoseEvaluator(("conjugate",), n_resamples=200, use_peduncle=False)], path, split=None)
    assert len(with_ped.per_fruit) == len(without.per_fruit) > 0
    # the attachment decides prolate vs oblate wherever a peduncle is seen near the fruit
    assert (with_ped.per_fruit["conjugate.decided_by"] == "peduncle").mean() > 0.5
    assert not (without.per_fruit["conjugate.decided_by"] == "peduncle").any()


def test_union_peduncles_simulate_a_model(tmp_path_factory):
    from tomatovision.evaluation.pose import PoseEvaluator

    path = small_dataset(tmp_path_factory, frames=6, seed=2)
    res = evaluate_pose(path, split=None, theta_modes=("conjugate",), n_resamples=100, peduncle_source="union")
    own = evaluate_pose(path, split=None, theta_modes=("conjugate",), n_resamples=100)
    assert len(res.per_fruit) == len(own.per_fruit) > 0
    a, b = res.metrics["modes"]["conjugate"], own.metrics["modes"]["conjugate"]
    assert a["n_ok"] + a["n_refused"] == b["n_ok"] + b["n_refused"]  # only the refusals may differ
    with pytest.raises(ValueError, match="peduncle_source"):
        PoseEvaluator(peduncle_source="nearest")


def test_flips_and_refusals_in_the_result():
    # a constructed per-fruit table: 5 answered (one a 75-deg flip), 2 refused ("ambiguous"; one guess a flip),
    # 1 failed for depth; counts, shares, coverage and the refusals-as-misses MAE follow from it
    from tomatovision.evaluation.pose import MISS_DEG, _mode_metrics

    amb = "ambiguous: the attachment (peduncle or calyx) and the depth gradient disagree (prolate / oblate)"
    phi = [1.0, 2.0, 3.0, 4.0, 75.0]
    rows = [{"c.ok": True, "c.reason": "", "c.refused": False, "c.phi_err_deg": p, "c.theta_err_deg": 2.0 * p,
             "c.phi_pred": 0.0, "c.theta_pred": 1.0, "c.theta_flipped": False, "theta_label": 1.0}
            for p in phi]
    rows += [{"c.ok": False, "c.reason": amb, "c.refused": True, "c.guess_phi_err_deg": g,
              "c.guess_theta_err_deg": 5.0} for g in (88.0, 3.0)]
    rows += [{"c.ok": False, "c.reason": "too little valid depth", "c.refused": False}]
    df = pd.DataFrame(rows)
    df["fruit_shape"], df["fruit_type"], df["distance_m"] = "prolate", "cherry", 0.3
    m = _mode_metrics(df, "c", dict(n_resamples=200, seed=0))
    assert m["n"] == 8 and m["n_ok"] == 5 and m["n_flips"] == 1 and m["flip_share"] == pytest.approx(0.2)
    assert m["n_refused"] == 2 and m["refusal_share"] == pytest.approx(0.25) and m["coverage"] == pytest.approx(5 / 8)
    assert m["refusal_reasons"] == {amb: 2} and m["failure_reasons"][amb] == 2
    assert m["phi_mae_deg"] == pytest.approx(17.0)
    assert m["phi_mae_refused_as_miss_deg"] == pytest.approx((85.0 + 2 * MISS_DEG) / 7)
    assert m["phi_mae_guessed_deg"] == pytest.approx((85.0 + 91.0) / 7)
    assert m["n_flips_refused"] == 1
    lo, hi = m["ci95"]["refusal_share"]
    assert 0 < lo < 0.25 < hi < 1


def test_refusals_reported_on_a_run(result):
    _, out, res = result
    m = json.loads((out / "metrics.json").read_text())
    df = pd.read_csv(out / "per_fruit.csv")
    for mode, mm in m["modes"].items():
        ref = df[f"{mode}.refused"].eq(True) if f"{mode}.refused" in df else pd.Series(False, index=df.index)
        assert mm["n_refused"] == ref.sum() and mm["refusal_share"] == pytest.approx(ref.mean())
        assert mm["coverage"] == pytest.approx(mm["n_ok"] / mm["n"])
    for k in ("n_flips", "refusal_share", "coverage", "phi_mae_refused_as_miss_deg"):
        assert k in m
    assert "refusals ('ambiguous'" in str(res) and "coverage" in str(res)


def test_report_rows_show_flips_and_refusals_beside_the_mae(result, tmp_path):
    from tomatovision.report.estimators import pose_section

    _, _, res = result
    rows = {r.metric: r for r in pose_section("gt", res, tmp_path).rows}
    mm = res.metrics["modes"]["conjugate"]
    flip = rows["conjugate: flip share (phi error > 45 deg)"]
    ref = rows["conjugate: refusal share ('ambiguous')"]
    miss = rows["conjugate: phi_mae_deg, refusals as 90-deg misses"]
    assert flip.ours == mm["flip_share"] and flip.n == mm["n_ok"]
    assert ref.ours == mm["refusal_share"] and ref.target == "<= 0.10" and ref.n == mm["n"]
    assert miss.ours == pytest.approx(mm["phi_mae_refused_as_miss_deg"]) and miss.ours >= mm["phi_mae_deg"] - 1e-9
