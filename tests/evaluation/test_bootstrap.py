"""Bootstrap intervals: coverage, width vs n, determinism, degenerate and tiny samples, stratified means."""
import math

import numpy as np
import pytest

from tomatovision.evaluation.bootstrap import Interval, bootstrap_ci, bootstrap_stats, mean_of_groups_ci, p90, rmse


def bernoulli(p, n, seed):
    return (np.random.default_rng(seed).random(n) < p).astype(float)


def test_bernoulli_ci_contains_p_and_has_the_normal_width():
    iv = bootstrap_ci(bernoulli(0.7, 400, 3), np.mean, n_resamples=2000, seed=0)
    assert iv.n == 400 and iv.lo < 0.7 < iv.hi
    assert iv.hi - iv.lo == pytest.approx(2 * 1.96 * math.sqrt(0.21 / 400), rel=0.15)  # 0.0898


def test_width_shrinks_like_one_over_sqrt_n():
    w = [(lambda iv: iv.hi - iv.lo)(bootstrap_ci(bernoulli(0.6, n, 5), np.mean, seed=1)) for n in (100, 400, 1600)]
    assert w[0] > w[1] > w[2]
    assert w[0] / w[2] == pytest.approx(4.0, rel=0.25)


def test_coverage_is_close_to_95_percent():
    hits = 0
    for s in range(120):
        iv = bootstrap_ci(bernoulli(0.3, 150, 1000 + s), np.mean, n_resamples=1000, seed=s)
        hits += iv.lo <= 0.3 <= iv.hi
    assert 0.88 <= hits / 120 <= 0.995


def test_seeded_and_deterministic():
    x = np.random.default_rng(0).gamma(2.0, 2.0, 300)
    a = bootstrap_ci(x, np.median, seed=7)
    assert a == bootstrap_ci(x, np.median, seed=7)
    assert a != bootstrap_ci(x, np.median, seed=8)


def test_several_statistics_share_resamples_and_match_point_values():
    x = np.random.default_rng(1).normal(5.0, 2.0, 500)
    ivs = bootstrap_stats(x, {"mean": np.mean, "median": np.median, "rmse": rmse, "p90": p90}, seed=0)
    assert ivs["mean"].value == pytest.approx(x.mean())
    assert ivs["rmse"].value == pytest.approx(math.sqrt((x * x).mean()))
    assert ivs["p90"].value == pytest.approx(np.percentile(x, 90))
    for iv in ivs.values():
        assert iv.lo < iv.value < iv.hi and iv.n == 500
    assert ivs["mean"].lo < 5.0 < ivs["mean"].hi


def test_degenerate_and_tiny_samples_never_give_nan():
    ones = bootstrap_ci(np.ones(50), np.mean)  # a proportion: Wilson, not a certainty
    assert (ones.value, ones.hi, ones.n, ones.method) == (1.0, 1.0, 50, "Wilson")
    assert ones.lo == pytest.approx(0.9287, abs=1e-3)
    const = bootstrap_ci(np.full(20, 3.5), np.mean)  # a constant measurement stays degenerate
    assert (const.value, const.lo, const.hi) == (3.5, 3.5, 3.5)
    one = bootstrap_ci([0.25], np.mean)
    assert one.value == 0.25 and one.lo is None and one.hi is None and one.n == 1
    empty = bootstrap_ci([], np.mean)
    assert empty == Interval(None, None, None, 0, method="BCa")
    with pytest.raises(ValueError, match="finite"):
        bootstrap_ci([1.0, float("nan")], np.mean)


def test_mean_of_category_accuracies_is_stratified():
    # Table 2 of the approach paper: 12/15, 9/15, 14/15 -> mean of the three accuracies 0.7778
    groups = [np.r_[np.ones(12), np.zeros(3)], np.r_[np.ones(9), np.zeros(6)], np.r_[np.ones(14), np.zeros(1)]]
    iv = mean_of_groups_ci(groups, seed=0)
    assert iv.value == pytest.approx((12 + 9 + 14) / 45) and iv.n == 45
    assert 0.62 < iv.lo < 0.72 and 0.84 < iv.hi < 0.92
    assert iv == mean_of_groups_ci(groups, seed=0)
    # an empty category is left out of the mean; a one-fruit category still allows an interval
    iv2 = mean_of_groups_ci([groups[0], [], [1.0]], seed=0)
    assert iv2.value == pytest.approx((0.8 + 1.0) / 2) and iv2.lo is not None and iv2.lo < iv2.value


def test_small_n_proportions_do_not_read_as_certainty():
    """I (n=2) 0 of 2 correct: [0, 0.66] (Wilson), never [0, 0]; the stratified mean covers a constant group."""
    two = bootstrap_ci([0.0, 0.0], np.mean)
    assert two.value == 0.0 and two.lo == 0.0 and two.hi == pytest.approx(0.6576, abs=1e-3)
    from scipy.stats import binomtest

    ref = binomtest(7, 9).proportion_ci(method="wilson")
    iv = bootstrap_ci(np.r_[np.ones(7), np.zeros(2)], np.mean)
    assert (iv.lo, iv.hi) == pytest.approx((ref.low, ref.high))
    mixed = mean_of_groups_ci([[0.0, 0.0], np.r_[np.ones(30), np.zeros(10)], np.r_[np.ones(20), np.zeros(20)]])
    assert mixed.lo < mixed.value < mixed.hi and mixed.hi - mixed.lo > 0.2
    allc = mean_of_groups_ci([[0.0, 0.0], [1.0, 1.0, 1.0]])
    assert allc.value == 0.5 and 0.0 < allc.lo < 0.5 < allc.hi < 1.0
