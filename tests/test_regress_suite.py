"""The CI accuracy-regression suite passes on this code, and fails when an estimator gets worse."""
import json
from functools import partial
from pathlib import Path

import pytest
from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.data.cards import fingerprint_path
from tomatovision.data.fingerprint import verify
from tomatovision.regress import read_suite, run_suite
from tomatovision.synth.cards import build_card

SUITES = Path(__file__).resolve().parents[1] / "eval" / "suites"
SUITE = SUITES / "ci.toml"
# the benchmark's CI card, and the second card's (another seed, the D435, 0.25-1.0 m: figures must generalise)
CI_SUITES = [SUITE, SUITES / "ci-d435.toml"]


@pytest.fixture(scope="module", autouse=True)
def ci_data():
    paths = []
    for suite in CI_SUITES:
        card = read_suite(suite)["data"]
        path, _ = build_card(card, progress=False)
        v = verify(path, fingerprint_path(card))
        assert v.ok, f"the CI card {card}'s dataset does not match its fingerprint:\n{v}"
        paths.append(path)
    return paths


@pytest.mark.parametrize("suite", CI_SUITES, ids=lambda p: p.stem)
def test_ci_suite_has_no_regression(suite):
    checks, _ = run_suite(suite)
    assert checks and all(c.ok for c in checks), "\n".join(f"{c.metric}: {c.now} vs {c.expected}" for c in checks)


def test_a_worse_estimator_makes_the_suite_fail(tmp_path, monkeypatch):
    """The approach stage alone, with sweep-3d made over-cautious: its accuracy falls and regress exits 1."""
    metric = "estimators.gt.approach.methods.sweep-3d.accuracy.mean"
    base = json.loads((SUITE.parent / read_suite(SUITE)["baseline"]).read_text())["metrics"][metric]
    (tmp_path / "b.json").write_text(json.dumps({"suite": "mini", "metrics": {metric: base}}))
    (tmp_path / "mini.toml").write_text(
        'name = "mini"\ndata = "tomato-synth-ci"\nsplit = "test"\nbaseline = "b.json"\nworkers = 1\n'
        '[estimators]\nmasks = ["gt"]\napproach = { methods = ["sweep-3d"] }\npose = { theta_modes = ["metric"] }\n'
        'position = { methods = ["bbox-mean"], regions = ["mask"] }\n')
    runner = CliRunner()
    ok = runner.invoke(main, ["regress", str(tmp_path / "mini.toml")])
    assert ok.exit_code == 0, ok.output

    from tomatovision.estimators import approach_sweep

    monkeypatch.setattr(approach_sweep, "classify_approach_sweep",
                        partial(approach_sweep.classify_approach_sweep, margin=0.03))  # blocks what is free
    bad = runner.invoke(main, ["regress", str(tmp_path / "mini.toml")])
    assert bad.exit_code == 1 and "REGRESSED" in bad.output
