"""Seeded bootstrap confidence intervals (scipy.stats.bootstrap) that never return NaN, and that do not read as
certainty at small n.

BCa by default; where BCa is undefined the percentile interval is used instead, and the method used is recorded.
The mean of a 0/1 sample (an accuracy, a success rate) gets the Wilson score interval instead: a bootstrap of
2 wrong answers out of 2 is [0, 0], Wilson's is [0, 0.66]. A stratified mean of such groups where a group is
degenerate (constant, or a single observation) widens to cover the mean of the groups' Wilson bounds. Fewer
than two observations of a non-binary sample give no interval (``lo = hi = None``).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import stats

N_RESAMPLES = 2000
LEVEL = 0.95


@dataclass(frozen=True)
class Interval:
    """A statistic, its bootstrap confidence interval (None when undefined) and the sample size."""

    value: float | None
    lo: float | None
    hi: float | None
    n: int
    level: float = LEVEL
    method: str = "BCa"

    def to_dict(self) -> dict:
        return {"value": self.value, "ci95" if self.level == 0.95 else f"ci{round(100 * self.level)}":
                None if self.lo is None else [self.lo, self.hi], "n": self.n}

    def __str__(self) -> str:
        if self.value is None:
            return f"- (n={self.n})"
        if self.lo is None:
            return f"{self.value:.3g} (n={self.n})"
        return f"{self.value:.3g} [{self.lo:.3g}, {self.hi:.3g}] (n={self.n})"


def _clean(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _run(data: tuple[np.ndarray, ...], statistic, n_resamples: int, seed: int, level: float, method: str):
    """scipy.stats.bootstrap; falls back to the percentile method when BCa gives a non-finite bound."""
    for m in ((method, "percentile") if method != "percentile" else ("percentile",)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # DegenerateDataWarning / divide warnings: handled by the fallback
            res = stats.bootstrap(data, statistic, n_resamples=n_resamples, confidence_level=level, method=m,
                                  rng=np.random.default_rng(seed), vectorized=True)
        lo, hi = np.atleast_1d(res.confidence_interval.low), np.atleast_1d(res.confidence_interval.high)
        if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)):
            return lo, hi, m
    return lo, hi, m


def bootstrap_stats(values, statistics: dict[str, Callable], *, n_resamples: int = N_RESAMPLES, seed: int = 0,
                    level: float = LEVEL, method: str = "BCa") -> dict[str, Interval]:
    """Intervals of several statistics of one sample from the same resamples.

    Each statistic is ``f(a, axis) -> reduced array`` (e.g. ``np.mean``); values must be finite.
    """
    x = np.asarray(values, dtype=float).ravel()
    if not np.all(np.isfinite(x)):
        raise ValueError("bootstrap values must be finite (failed estimates are excluded before this)")
    names = list(statistics)
    n = len(x)
    if n == 0:
        return {k: Interval(None, None, None, 0, level, method) for k in names}
    if is_binary(x) and all(statistics[k] is np.mean for k in names):
        return {k: wilson(x, level) for k in names}
    point = {k: _clean(statistics[k](x, axis=-1)) for k in names}
    if n < 2 or np.ptp(x) == 0.0:
        return {k: Interval(point[k], point[k] if n >= 2 else None, point[k] if n >= 2 else None, n, level,
                            "degenerate") for k in names}

    def stat(a, axis=-1):
        return np.stack([np.asarray(statistics[k](a, axis=axis), float) for k in names])

    lo, hi, used = _run((x,), stat, n_resamples, seed, level, method)
    return {k: Interval(point[k], _clean(lo[i]), _clean(hi[i]), n, level, used) for i, k in enumerate(names)}


def is_binary(x: np.ndarray) -> bool:
    return bool(len(x)) and bool(np.all((x == 0) | (x == 1)))


def wilson(x, level: float = LEVEL) -> Interval:
    """The Wilson score interval of the proportion of ones in a 0/1 sample (scipy.stats.binomtest)."""
    x = np.asarray(x, dtype=float).ravel()
    k, n = int(x.sum()), len(x)
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=level, method="wilson")
    return Interval(k / n, float(ci.low), float(ci.high), n, level, "Wilson")


def bootstrap_ci(values, statistic: Callable = np.mean, **kw) -> Interval:
    """Interval of one statistic (``f(a, axis)``) of a sample; see :func:`bootstrap_stats`."""
    return bootstrap_stats(values, {"s": statistic}, **kw)["s"]


def mean_of_groups_ci(groups: Sequence, *, n_resamples: int = N_RESAMPLES, seed: int = 0, level: float = LEVEL,
                      method: str = "BCa") -> Interval:
    """Interval of the mean of the group means (e.g. the mean of per-category accuracies, as Table 2 of
    approach-direction-ellipse-yolov8.txt averages them), resampling each group independently (stratified).

    Empty groups are left out of the mean; n is the total number of observations.
    """
    gs = [np.asarray(g, dtype=float).ravel() for g in groups]
    gs = [g for g in gs if len(g)]
    n = int(sum(len(g) for g in gs))
    if not gs:
        return Interval(None, None, None, 0, level, method)
    value = _clean(np.mean([g.mean() for g in gs]))
    degenerate = [len(g) < 2 or np.ptp(g) == 0.0 for g in gs]
    binary = all(is_binary(g) for g in gs)
    if binary and any(degenerate):  # a constant group's resamples are all alike: cover its Wilson bounds
        w = [wilson(g, level) for g in gs]
        lo_w, hi_w = float(np.mean([i.lo for i in w])), float(np.mean([i.hi for i in w]))
        if all(degenerate):
            return Interval(value, lo_w, hi_w, n, level, "mean of Wilson bounds")
        data = tuple(g if len(g) >= 2 else np.repeat(g, 2) for g in gs)
        lo, hi, used = _run(data, lambda *a, axis=-1: np.mean([np.mean(g, axis=axis) for g in a], axis=0),
                            n_resamples, seed, level, method)
        return Interval(value, min(_clean(lo[0]), lo_w), max(_clean(hi[0]), hi_w), n, level,
                        f"{used}, widened to the mean of Wilson bounds")
    if all(degenerate):
        small = any(len(g) < 2 for g in gs)
        return Interval(value, None if small else value, None if small else value, n, level, "degenerate")

    def stat(*a, axis=-1):
        return np.mean([np.mean(g, axis=axis) for g in a], axis=0)

    # a group of one observation cannot be resampled by scipy (it needs >= 2): pad it as a constant group
    data = tuple(g if len(g) >= 2 else np.repeat(g, 2) for g in gs)
    lo, hi, used = _run(data, stat, n_resamples, seed, level, method)
    return Interval(value, _clean(lo[0]), _clean(hi[0]), n, level, used)


def rmse(a, axis=-1):
    """Root mean square along ``axis``."""
    a = np.asarray(a, float)
    return np.sqrt(np.mean(a * a, axis=axis))


def p90(a, axis=-1):
    """90th percentile along ``axis``."""
    return np.percentile(a, 90, axis=axis)
