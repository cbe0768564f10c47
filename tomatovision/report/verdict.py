"""Verdicts of a figure against its target, decided by the 95 % interval, not the point value.

met: the whole interval is on the good side of the target; missed: the whole interval is on the bad side;
undecided: the interval spans the target. A figure without an interval is decided by its point value, and
says so (``rule == "point value"``).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

MET, MISSED, UNDECIDED = "met", "missed", "undecided"
_TARGET = re.compile(r"^\s*(<=|>=)\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*$")


def parse_target(target: str) -> tuple[str, float]:
    """``">= 0.85"`` -> ``(">=", 0.85)``; anything else is a ValueError naming the text."""
    m = _TARGET.match(target or "")
    if not m:
        raise ValueError(f"target {target!r}: expected '<= NUMBER' or '>= NUMBER'")
    return m.group(1), float(m.group(2))


@dataclass(frozen=True)
class Verdict:
    status: str  # met | missed | undecided
    rule: str  # "95 % interval" or "point value"

    def text(self) -> str:
        """What the tables print: ``met``, ``MISSED``, ``undecided``; ``(point value)`` without an interval."""
        s = MISSED.upper() if self.status == MISSED else self.status
        return s + (" (point value)" if self.rule == "point value" else "")


def _bound(b, default: float) -> float:
    return default if b is None or (isinstance(b, float) and math.isnan(b)) else float(b)


def judge(value: float | None, ci, target: str) -> Verdict | None:
    """The verdict of ``value [ci]`` against ``target`` (``<= x`` or ``>= x``); None without a target or value.

    A missing interval bound counts as unbounded on that side (e.g. a median whose upper bound is a failure)."""
    if not target or value is None:
        return None
    op, t = parse_target(target)
    if ci is None or all(b is None for b in ci):
        ok = value <= t if op == "<=" else value >= t
        return Verdict(MET if ok else MISSED, "point value")
    lo, hi = _bound(ci[0], -math.inf), _bound(ci[1], math.inf)
    good, bad = (hi <= t, lo > t) if op == "<=" else (lo >= t, hi < t)
    return Verdict(MET if good else MISSED if bad else UNDECIDED, "95 % interval")


def n_to_decide(value: float, ci, n: int | None, target: str) -> int | None:
    """About how many observations would make an undecided interval clear the target (its half-width shrinks
    as 1/sqrt(n)); None when it cannot be said (no n, no finite interval, the value on the target)."""
    if not n or ci is None or None in ci:
        return None
    _, t = parse_target(target)
    half, gap = (float(ci[1]) - float(ci[0])) / 2.0, abs(float(value) - t)
    if gap <= 0 or not math.isfinite(half) or half <= 0:
        return None
    return max(int(n) + 1, math.ceil(n * (half / gap) ** 2))
