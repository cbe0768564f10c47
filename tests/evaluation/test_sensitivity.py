"""The label-protocol sensitivity study (evaluation/sensitivity.py): exact relabelling, sweep-3d with the
same radius, a wider gripper frees fewer fronts."""
from __future__ import annotations

import json

from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.evaluation import evaluate_approach
from tomatovision.evaluation.sensitivity import format_sensitivity, label_protocol_sensitivity

from . import small_dataset


def test_sensitivity_rows(tmp_path_factory):
    path = small_dataset(tmp_path_factory, frames=4, seed=3)
    rows = label_protocol_sensitivity(path, split=None, radii=(0.015, 0.040, 0.08), n_resamples=100)
    assert [r["ee_radius_m"] for r in rows] == [0.015, 0.040, 0.08]
    fronts = [r["label_mix"].get("front", 0) for r in rows]
    assert fronts[0] >= fronts[1] >= fronts[2] and fronts[0] > fronts[2]  # a wider gripper is blocked more
    assert len({sum(r["label_mix"].values()) for r in rows}) == 1  # the same visible fruits each time
    # at the dataset's own protocol (40 mm) the relabelled figures equal the plain evaluation's
    plain = evaluate_approach(path, split=None, n_resamples=100, methods=("ellipse", "sweep-3d")).metrics
    for name in ("ellipse", "sweep-3d"):
        assert rows[1]["methods"][name]["mean"] == plain["methods"][name]["accuracy"]["mean"]
    md = format_sensitivity(rows)
    assert md.count("\n") == 4 and "| 15 |" in md and "sweep-3d mean" in md


def test_sensitivity_cli(tmp_path_factory, tmp_path):
    path = small_dataset(tmp_path_factory, frames=2, seed=4)
    res = CliRunner().invoke(main, ["evaluate", "approach-sensitivity", "--data", str(path), "--split", "all",
                                    "--radii", "20,40", "--resamples", "100", "--out", str(tmp_path / "s")])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "s" / "sensitivity.json").read_text())
    assert [r["ee_radius_m"] for r in doc["rows"]] == [0.02, 0.04]
    bad = CliRunner().invoke(main, ["evaluate", "approach-sensitivity", "--data", str(path), "--radii", "a,b",
                                    "--out", str(tmp_path / "t")])
    assert bad.exit_code == 2 and "--radii" in bad.output
