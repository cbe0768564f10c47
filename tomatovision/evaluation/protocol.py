"""The evaluation protocol: which fruits each task scores, and the distance bins (docs/evaluation.md).

approach -- visible_fraction >= 0.5 and a label in left / front / right; "blocked" fruits (no free direction)
            are counted and reported apart.
pose     -- the pose of a near-spherical fruit is undefined, so: elongation >= 1.15 (max / min of the semi-axis
            along the growth axis and the mean transverse semi-axis), visible_fraction >= 0.9 and
            |theta_deg| <= 60 (the axis' projection on the image is well defined).
position -- visible_fraction >= 0.5; headline figures over distances 0.15-0.5 m; 10 cm distance bins.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..labels import FruitLabel

DIRECTIONS = ("left", "front", "right")
BIN_M = 0.10
HEADLINE_RANGE_M = (0.15, 0.5)


@dataclass(frozen=True)
class ApproachProtocol:
    min_visible: float = 0.5

    def rules(self, lab: FruitLabel) -> dict[str, bool]:
        """Rule name -> whether the fruit fails it (is excluded by it)."""
        return {f"visible_fraction<{self.min_visible:g}": lab.visible_fraction < self.min_visible}


@dataclass(frozen=True)
class PoseProtocol:
    min_elongation: float = 1.15
    min_visible: float = 0.9
    max_abs_theta_deg: float = 60.0

    def rules(self, lab: FruitLabel) -> dict[str, bool]:
        return {f"elongation<{self.min_elongation:g}": elongation(lab) < self.min_elongation,
                f"visible_fraction<{self.min_visible:g}": lab.visible_fraction < self.min_visible,
                f"|theta_deg|>{self.max_abs_theta_deg:g}": abs(lab.theta_deg) > self.max_abs_theta_deg}


@dataclass(frozen=True)
class PositionProtocol:
    min_visible: float = 0.5
    headline_range_m: tuple[float, float] = HEADLINE_RANGE_M
    bin_m: float = BIN_M

    def rules(self, lab: FruitLabel) -> dict[str, bool]:
        return {f"visible_fraction<{self.min_visible:g}": lab.visible_fraction < self.min_visible}


def elongation(lab: FruitLabel) -> float:
    """max / min of the semi-axis along the growth axis and the mean of the two transverse semi-axes."""
    a = float(lab.semi_axes[0])
    t = 0.5 * (float(lab.semi_axes[1]) + float(lab.semi_axes[2]))
    lo, hi = min(a, t), max(a, t)
    return hi / lo if lo > 0 else math.inf


def shape_of(lab: FruitLabel) -> str:
    """"prolate" when the growth-axis semi-axis is the longer, else "oblate"."""
    return "prolate" if lab.semi_axes[0] >= 0.5 * (lab.semi_axes[1] + lab.semi_axes[2]) else "oblate"


def distance_bin(d: float, bin_m: float = BIN_M) -> tuple[float, float]:
    """The [lo, hi) bin of width ``bin_m`` holding distance ``d`` (m), bounds rounded to mm."""
    k = math.floor(d / bin_m + 1e-9)
    return round(k * bin_m, 3), round((k + 1) * bin_m, 3)


def bin_label(lo: float, hi: float) -> str:
    return f"{lo:.2f}-{hi:.2f}"


class Exclusions:
    """Counts of fruits excluded by each rule (a fruit failing several rules counts under each) and in all."""

    def __init__(self) -> None:
        self.by_rule: dict[str, int] = {}
        self.n_seen = 0
        self.n_excluded = 0

    def check(self, rules: dict[str, bool]) -> bool:
        """Record one fruit's rule outcomes; True when it is scored."""
        self.n_seen += 1
        failed = [k for k, v in rules.items() if v]
        for k in rules:
            self.by_rule.setdefault(k, 0)
        for k in failed:
            self.by_rule[k] += 1
        if failed:
            self.n_excluded += 1
        return not failed

    def merge(self, other: "Exclusions") -> None:
        """Add another's counts (a parallel run's later frames)."""
        self.n_seen += other.n_seen
        self.n_excluded += other.n_excluded
        for k, v in other.by_rule.items():
            self.by_rule[k] = self.by_rule.get(k, 0) + v

    def to_dict(self) -> dict:
        return {"n_fruits": self.n_seen, "n_excluded": self.n_excluded, "excluded_by_rule": dict(self.by_rule)}
