"""Position evaluation: errors and bias from the table, distance bins, the noise floor, metrics and plots."""
import json

import cv2
import numpy as np
import pandas as pd
import pytest

from tomatovision.data import load
from tomatovision.evaluation import evaluate_position
from tomatovision.geometry import sphere_circle
from tomatovision.camera import CameraIntrinsics

from . import small_dataset

METHODS = ("bbox-mean", "cap-mean", "sphere-lsq")


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    path = small_dataset(tmp_path_factory)
    out = tmp_path_factory.mktemp("position")
    return path, out, evaluate_position(path, split=None, methods=METHODS, regions=("mask", "box"), out=out,
                                        n_resamples=500)


def test_errors_and_bias_recomputed_from_the_table(result):
    path, out, res = result
    df = pd.read_csv(out / "per_fruit.csv")
    labels = {lab.fruit_id: lab for _, lab in load(path).fruit_labels()}
    assert sorted(df["fruit_id"]) == sorted(f for f, lab in labels.items() if lab.visible_fraction >= 0.5)
    for k in ("bbox-mean/mask", "sphere-lsq/box"):
        g = df[df[f"{k}.ok"].astype(bool)]
        c = g[["x_label", "y_label", "z_label"]].to_numpy()
        e = g[[f"{k}.x", f"{k}.y", f"{k}.z"]].to_numpy() - c
        err = 1000 * np.linalg.norm(e, axis=1)
        los = 1000 * (e * c).sum(1) / np.linalg.norm(c, axis=1)
        assert np.allclose(err, g[f"{k}.err_mm"], atol=1e-3) and np.allclose(los, g[f"{k}.los_err_mm"], atol=1e-3)
        mm = res.metrics["methods"][k]
        assert mm["median_mm"] == pytest.approx(np.median(err), abs=1e-3)
        assert mm["rmse_mm"] == pytest.approx(np.sqrt(np.mean(err ** 2)), abs=1e-3)
        assert mm["bias_mm"] == pytest.approx(np.mean(los), abs=1e-3)
        assert mm["ci95"]["median_mm"][0] <= mm["median_mm"] <= mm["ci95"]["median_mm"][1]
        assert sum(b["n"] for b in mm["by_distance"].values()) == len(df)
        near = df[(df["distance_m"] >= 0.15) & (df["distance_m"] < 0.5)]
        assert mm["headline"]["n"] == len(near)


def test_sane_values_and_the_noise_floor(result):
    _, _, res = result
    m = res.metrics["methods"]
    # bbox-mean moves the cap mean back by a full radius: about r/3 too far along the line of sight
    assert m["bbox-mean/mask"]["bias_mm"] > 2.0
    assert m["sphere-lsq/mask"]["median_mm"] < 10.0 and m["cap-mean/mask"]["median_mm"] < 10.0
    floor = res.metrics["noise_model"]
    assert res.metrics["noise_model"]["cameras"] == {"d405": len(res.per_fruit)}
    assert 0.0 < floor["noise_floor_median_mm"] < 1.0
    fl = res.per_fruit["floor_median_mm"].dropna()
    assert len(fl) == len(res.per_fruit) and (fl > 0).all()
    best = res.metrics["headline"]["best"]
    assert best in m and res.metrics["headline"]["median_mm"] == m[best]["headline"]["median_mm"]
    assert res.metrics["headline"]["ratio_to_floor"] == pytest.approx(
        m[best]["headline"]["median_mm"] / m[best]["headline"]["noise_floor_median_mm"])
    assert res.metrics["paper"]["scenes"]["C"]["error_mm"] == 40.6


def test_metrics_json_and_plots(result):
    _, out, res = result
    text = (out / "metrics.json").read_text()
    assert "NaN" not in text
    m = json.loads(text)
    for k in ("median_mm", "mean_mm", "rmse_mm", "bias_mm"):
        assert k in m["methods"]["sphere-lsq/mask"]
        for b in m["methods"]["sphere-lsq/mask"]["by_distance"].values():
            assert k in b and "noise_floor_median_mm" in b
    assert "16.3" in str(res) and "noise floor" in str(res)
    for name in ("error_vs_distance", "error_histograms", "gallery_bbox-mean_box"):
        img = cv2.imread(str(out / f"{name}.png"))
        assert img is not None and img.shape[0] > 100, name


def test_sphere_circle_on_the_axis():
    intr = CameraIntrinsics.from_model("d405")
    (u, v), r = sphere_circle((0.0, 0.0, 0.5), 0.03, intr)
    assert (u, v) == (320.0, 240.0) and r == pytest.approx(433 * 0.03 / np.sqrt(0.25 - 0.0009))
    assert sphere_circle((0.0, 0.0, 0.02), 0.03, intr) is None


def test_failure_reasons_are_grouped_by_kind():
    from tomatovision.evaluation.base import reason_counts

    got = reason_counts(["fitted radius 505044.8 mm outside (0.004, 0.12)", "empty region",
                         "fitted radius 1e5 mm outside (0.004, 0.12)"])
    assert got == {"fitted radius # mm outside (#, #)": 2, "empty region": 1}


def test_headline_compares_methods_on_the_same_fruits_and_never_picks_an_absurd_one():
    import pandas as pd

    from tomatovision.evaluation.position import _best, _headline_compare
    from tomatovision.evaluation.protocol import PositionProtocol

    n = 40
    rng = np.random.default_rng(0)
    df = pd.DataFrame({"distance_m": np.full(n, 0.3)})
    df["a.ok"], df["a.err_mm"] = True, rng.uniform(2, 4, n)  # good, answers all
    df["b.ok"], df["b.err_mm"] = True, rng.uniform(0.5, 1, n)  # best median, but 3 answers absurd
    df.loc[:2, "b.err_mm"] = 900.0
    df["c.ok"] = np.arange(n) >= 10  # tiny errors, but refuses a quarter of the fruits
    df["c.err_mm"] = np.where(df["c.ok"], 0.3, np.nan)
    cmp = _headline_compare(df, ["a", "b", "c"], PositionProtocol(), dict(n_resamples=200, seed=0))
    m = cmp["methods"]
    assert cmp["n"] == n and cmp["n_common"] == 30
    assert not m["b"]["eligible"] and "50 mm" in m["b"]["not_eligible_because"]
    assert not m["c"]["eligible"] and "fails on 25.0 %" in m["c"]["not_eligible_because"]
    assert m["a"]["eligible"] and _best(cmp) == "a"
    # with failures counted: c's misses count, so within-10-mm is 0.75 and its median lands on a real answer
    assert m["c"]["with_failures"]["within_10mm"] == pytest.approx(0.75)
    assert m["c"]["with_failures"]["failure_rate"] == pytest.approx(0.25)
    assert m["c"]["common"]["median_mm"] == pytest.approx(0.3)
    assert m["b"]["max_error_mm"] == 900.0


def test_with_failures_median_whose_upper_bound_is_a_failure_prints():
    import pandas as pd

    from tomatovision.evaluation.position import _headline_compare
    from tomatovision.evaluation.protocol import PositionProtocol
    from tomatovision.evaluation.report_table import fmt

    n = 30  # 40 % failures: the median is an answer, its upper bound falls on a failure
    df = pd.DataFrame({"distance_m": np.full(n, 0.3), "a.ok": np.arange(n) >= 12})
    df["a.err_mm"] = np.where(df["a.ok"], np.linspace(1, 5, n), np.nan)
    w = _headline_compare(df, ["a"], PositionProtocol(), dict(n_resamples=200, seed=0))["methods"]["a"]["with_failures"]
    assert w["median_mm"] is not None and w["ci95"]["median_mm"][1] is None
    assert fmt(w["median_mm"], w["ci95"]["median_mm"], 1).endswith(", -]")
