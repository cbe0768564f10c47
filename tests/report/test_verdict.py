"""Verdicts from the 95 % interval (met / missed / undecided), the point-value rule without one, in both directions."""
import pytest

from tomatovision.report import Row, judge
from tomatovision.report.verdict import n_to_decide, parse_target


@pytest.mark.parametrize("value, ci, target, status", [
    (3.12, (2.12, 5.77), "<= 3", "undecided"),  # issue 23: the interval spans the target
    (2.50, (2.00, 2.90), "<= 3", "met"),
    (2.00, (1.50, 3.00), "<= 3", "met"),  # the bound on the target is on the good side
    (3.50, (3.10, 4.00), "<= 3", "missed"),
    (3.50, (3.00, 4.00), "<= 3", "undecided"),
    (0.90, (0.86, 0.95), ">= 0.85", "met"),
    (0.86, (0.85, 0.95), ">= 0.85", "met"),
    (0.80, (0.70, 0.84), ">= 0.85", "missed"),
    (0.856, (0.753, 0.918), ">= 0.90", "undecided"),
    (1.000, (0.676, 1.000), ">= 0.96", "undecided"),  # 8 of 8 trials: not enough to say 96 %
    (4.0, (3.5, None), "<= 5", "undecided"),  # an unbounded upper bound (a failure) cannot be met
    (6.0, (5.5, None), "<= 5", "missed"),
])
def test_interval_decides(value, ci, target, status):
    v = judge(value, ci, target)
    assert (v.status, v.rule) == (status, "95 % interval")
    assert v.text() == {"met": "met", "missed": "MISSED", "undecided": "undecided"}[status]


@pytest.mark.parametrize("value, target, status, text", [
    (0.80, ">= 0.96", "missed", "MISSED (point value)"),
    (0.97, ">= 0.96", "met", "met (point value)"),
    (16.6, "<= 1.5", "missed", "MISSED (point value)"),
    (1.2, "<= 1.5", "met", "met (point value)"),
])
def test_without_an_interval_the_point_value_decides_and_says_so(value, target, status, text):
    for ci in (None, (None, None)):
        v = judge(value, ci, target)
        assert (v.status, v.rule, v.text()) == (status, "point value", text)


def test_no_target_or_no_value_has_no_verdict_and_a_bad_target_is_named():
    assert judge(0.5, (0.4, 0.6), "") is None and judge(None, None, ">= 0.5") is None
    assert parse_target(">= 0.85") == (">=", 0.85) and parse_target("<=5") == ("<=", 5.0)
    with pytest.raises(ValueError, match="target '< 3': expected '<= NUMBER' or '>= NUMBER'"):
        judge(1.0, None, "< 3")


def test_row_verdict_and_met():
    assert Row("x", 3.12, (2.12, 5.77), 47, target="<= 3").verdict() == "undecided"
    assert Row("x", 3.12, (2.12, 5.77), 47, target="<= 3").met is None
    assert Row("x", 2.0, (1.5, 2.5), 47, target="<= 3").met is True
    assert Row("x", 0.8, None, target=">= 0.96").met is False
    assert Row("x", 0.8).verdict() == "" and Row("x", 0.8).met is None


def test_n_to_decide_scales_the_half_width_as_one_over_sqrt_n():
    # half-width 0.0825, gap to the target 0.044: 102 * (0.0825 / 0.044) ** 2 = 358.6
    assert n_to_decide(0.856, (0.753, 0.918), 102, ">= 0.90") == 359
    assert n_to_decide(3.12, (2.12, 5.77), 47, "<= 3") == 10871  # 47 * (1.825 / 0.12) ** 2
    assert n_to_decide(3.0, (2.0, 4.0), 47, "<= 3") is None  # on the target: no n decides it
    assert n_to_decide(3.2, (2.0, 4.0), None, "<= 3") is None and n_to_decide(3.2, (2.0, None), 9, "<= 3") is None
