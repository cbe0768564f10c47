"""``evaluate control``: files, metrics, paper comparison, sweeps, CLI and the benchmark hook."""
from __future__ import annotations

import csv
import json

import pytest
from click.testing import CliRunner

from tomatovision.cli.control import control
from tomatovision.control.episode_factory import TrialConfig
from tomatovision.control.evaluate import run_control
from tomatovision.evaluation.control import summarise, wilson


def test_wilson_interval():
    lo, hi = wilson(10, 12)
    z, n, p = 1.959964, 12, 10 / 12  # the score interval by its formula
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * ((p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5) / (1 + z * z / n)
    assert (lo, hi) == pytest.approx((centre - half, centre + half), abs=1e-6)
    assert (lo, hi) == pytest.approx((0.5520, 0.9530), abs=1e-4)
    assert wilson(12, 12)[1] == pytest.approx(1.0) and wilson(12, 12)[0] == pytest.approx(0.7575, abs=1e-4)
    with pytest.raises(ValueError):
        wilson(0, 0)


def test_evaluate_writes_metrics_trials_plots_and_sweeps(tmp_path):
    m = run_control(TrialConfig("hvsc-fuzzy", perception="oracle"), 6, 3, tmp_path, sweeps=("noise", "distance"),
                    sweep_trials=2).metrics
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["success_rate"] == m["success_rate"] == 1.0 and saved["n"] == 6
    assert saved["mean_time_s"] == pytest.approx(saved["mean_servo_time_s"] + 1.5, abs=1e-3)
    assert 2.0 < saved["mean_time_s"] < 15.0
    assert saved["ci95"] == pytest.approx(list(wilson(6, 6)), abs=1e-4)
    assert set(saved["by_variant"]) == {"30", "45", "60"}
    assert saved["paper"]["by_growth_angle"]["45"]["paper"] == 0.945
    assert saved["paper"]["mean_time_s"]["paper"] == 9.40
    rows = list(csv.DictReader(open(tmp_path / "per_trial.csv")))
    assert len(rows) == 6 and all(r["success"] == "1" for r in rows)
    assert all(float(r["switch_ibvs_s"]) < float(r["switch_cut_s"]) for r in rows)
    for name in ("errors", "camera_path", "joints", "sweep_noise", "sweep_distance"):
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 5000
    assert [r["noise_scale"] for r in saved["sweep_noise"]] == [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0]
    assert len(list(csv.reader(open(tmp_path / "sweep_distance.csv")))) == 5


def test_grasp_evaluation_compares_with_table_2(tmp_path):
    m = run_control(TrialConfig("l1va"), 4, 0, tmp_path, plots=False).metrics
    assert m["set"] == "grasp"
    assert m["paper"]["by_placement"]["lateral"]["paper_hits"] == [0, 12]
    assert m["by_variant"]["center"]["n"] == 2
    assert m["mean_est_err_mm"] > 0
    assert 0 < m["mean_acquired_s"] < m["mean_switch_grasp_s"]  # 6 observations before moving


def test_summarise_counts_failures():
    empty = dict.fromkeys(("phi_err_deg", "theta_err_deg", "est_err_mm", "switch_ibvs_s", "switch_cut_s",
                           "acquired_s", "switch_observe1_s", "switch_grasp_s"))
    rows = [{**empty, "success": 1, "failure": "", "harvest_time_s": 5.0, "time_s": 3.5, "pos_err_mm": 1.0},
            {**empty, "success": 0, "failure": "lost", "harvest_time_s": 1.0, "time_s": 1.0, "pos_err_mm": None}]
    s = summarise(rows)
    assert s["success_rate"] == 0.5 and s["failures"] == {"lost": 1}
    assert s["mean_time_s"] == 5.0 and s["mean_pos_err_mm"] == 1.0 and "mean_phi_err_deg" not in s
    with pytest.raises(ValueError):
        summarise([])


def test_cli(tmp_path):
    out = tmp_path / "cli"
    r = CliRunner().invoke(control, ["--controller", "b2va", "--trials", "2", "--seed", "1", "--no-plots",
                                     "--no-progress", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "success 2/2" in r.output
    assert json.loads((out / "metrics.json").read_text())["success_rate"] == 1.0
    r = CliRunner().invoke(control, ["--controller", "hvsc", "--trials", "1", "--model", "x", "--out", str(out)])
    assert r.exit_code != 0 and "--model needs --mode render" in r.output
    r = CliRunner().invoke(control, ["--controller", "l1va", "--trials", "1", "--keep-path-occluders",
                                     "--out", str(out)])
    assert r.exit_code != 0 and "applies to the growth-angle set" in r.output
    r = CliRunner().invoke(control, ["--controller", "hvsc", "--set", "grasp", "--out", str(tmp_path / "new")])
    assert r.exit_code != 0 and "runs on the 'growth-angle' set" in r.output
    assert not (tmp_path / "new").exists()  # a failed run leaves no folder behind
    again = CliRunner().invoke(control, ["--controller", "b2va", "--trials", "1", "--no-plots", "--no-progress",
                                         "--out", str(out)])
    assert again.exit_code == 2 and "not empty" in again.output  # never into a folder holding a report
    again = CliRunner().invoke(control, ["--controller", "b2va", "--trials", "1", "--no-plots", "--no-progress",
                                         "--out", str(out), "--overwrite"])
    assert again.exit_code == 0 and "success 1/1" in again.output
    assert json.loads((out / "metrics.json").read_text())["n"] == 1


def test_bench_hook():
    from tomatovision.control import bench

    res = bench.run(n=6)
    assert res["harvest_hvsc_fuzzy"]["episodes"] == 6 and res["episodes_per_min"] > 0
    assert res["harvest_hvsc_fuzzy"]["success_rate"] == 1.0
    assert isinstance(res["meets_target"], bool)


def test_workers_give_the_same_rows():
    from tomatovision.control.episode_factory import TrialConfig
    from tomatovision.control.evaluate import run_trials
    from tomatovision.engine.options import EngineOptions

    cfg = TrialConfig("hvsc-fuzzy")
    assert run_trials(cfg, "growth-angle", 4, 5) == run_trials(cfg, "growth-angle", 4, 5, options=EngineOptions(workers=2))
