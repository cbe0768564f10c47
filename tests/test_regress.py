"""The regression engine: comparisons, baselines, bad suite files (the stage runs are tested in tests/eval)."""
import json

import pytest

from tomatovision.regress import Check, SuiteError, compare, flatten, format_checks, read_baseline, read_suite


def test_flatten_keeps_numbers_only():
    assert flatten({"a": {"b": 1, "c": {"d": 0.5}}, "e": "x", "f": True}) == {"a.b": 1.0, "a.c.d": 0.5}


@pytest.mark.parametrize("direction, now, ok", [("higher", 0.89, True), ("higher", 0.87, False),
                                                ("lower", 3.2, True), ("lower", 3.4, False)])
def test_check_direction_and_allowance(direction, now, ok):
    expected = 0.9 if direction == "higher" else 3.0
    allowed = 0.02 if direction == "higher" else 0.3
    assert Check("m", expected, direction, allowed, now).ok is ok


def test_missing_or_nan_metric_is_a_regression():
    base = {"a.b": {"expected": 1.0, "direction": "higher", "allowed": 0.1}}
    (c,) = compare({"a": {}}, base)
    assert c.verdict == "MISSING" and not c.ok
    assert not Check("m", 1.0, "higher", 0.1, float("nan")).ok


def test_table_lists_every_metric():
    checks = compare({"a": {"b": 0.5}}, {"a.b": {"expected": 0.6, "direction": "higher", "allowed": 0.05}})
    table = format_checks(checks)
    assert "a.b" in table and "REGRESSED" in table


def test_bad_suite_and_baseline_files_name_the_field(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('name = "x"\ndata = "d"\nbaseline = "b.json"\n')
    with pytest.raises(SuiteError, match=r"s.toml: stages: needs at least one stage table"):
        read_suite(p)
    p.write_text("name = [")
    with pytest.raises(SuiteError, match=r"<toml>"):
        read_suite(p)
    b = tmp_path / "b.json"
    b.write_text(json.dumps({"metrics": {"m": {"expected": 1, "direction": "up", "allowed": 0}}}))
    with pytest.raises(SuiteError, match=r"metrics.m.direction"):
        read_baseline(b)
    with pytest.raises(SuiteError, match="not found"):
        read_baseline(tmp_path / "none.json")
