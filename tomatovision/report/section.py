"""One stage's part of a report."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .verdict import MET, MISSED, Verdict, judge


@dataclass
class Row:
    """A headline figure: ours (with its 95 % interval and sample size) beside the paper's, and the target.

    ``todo``: the next step when the target is missed; ``more``: how to get more observations when the interval
    leaves the verdict undecided (called with about how many observations would decide it); ``unit``: what ``n``
    counts."""

    metric: str
    ours: float | None
    ci: tuple[float, float] | None = None
    n: int | None = None
    paper: str = "-"
    target: str = ""
    digits: int = 3
    todo: str = ""
    more: Callable[[int], str] | None = None
    unit: str = "observations"

    def ours_text(self) -> str:
        if self.ours is None:
            return "-"
        s = f"{self.ours:.{self.digits}f}"
        if self.ci is not None and not all(b is None for b in self.ci):
            lo, hi = ("-" if b is None else f"{b:.{self.digits}f}" for b in self.ci)
            s += f" [{lo}, {hi}]"
        return s

    @property
    def judged(self) -> Verdict | None:
        """met / missed / undecided from the interval (or the point value without one); None: no target."""
        return judge(self.ours, self.ci, self.target)

    @property
    def met(self) -> bool | None:
        """True: met, False: missed, None: undecided or no target."""
        v = self.judged
        return None if v is None or v.status not in (MET, MISSED) else v.status == MET

    def verdict(self) -> str:
        v = self.judged
        return "" if v is None else v.text()


@dataclass
class Section:
    """A stage's rows, tables, text and images; ``about``: what it measured, on which data (the summary's
    line); ``frames``: per gallery image the frame ids it draws, in order; ``review``: the dataset argument of
    ``tomatovision review`` that serves those frames; ``notes``: lines for the summary box."""

    key: str
    title: str
    rows: list[Row] = field(default_factory=list)
    text: str = ""
    tables: list[tuple[str, pd.DataFrame]] = field(default_factory=list)
    images: list[Path] = field(default_factory=list)
    failed: str | None = None  # the error, when the stage could not run
    about: str = ""
    frames: dict[Path, list] = field(default_factory=dict)
    review: str = ""
    notes: list[str] = field(default_factory=list)
