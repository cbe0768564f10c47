"""One stage's part of a report."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd


@dataclass
class Row:
    """A headline figure: ours (with its 95 % interval and sample size) beside the paper's, and the target."""

    metric: str
    ours: float | None
    ci: tuple[float, float] | None = None
    n: int | None = None
    paper: str = "-"
    target: str = ""
    met: bool | None = None
    digits: int = 3

    def ours_text(self) -> str:
        if self.ours is None:
            return "-"
        s = f"{self.ours:.{self.digits}f}"
        if self.ci is not None and None not in self.ci:
            s += f" [{self.ci[0]:.{self.digits}f}, {self.ci[1]:.{self.digits}f}]"
        return s

    def verdict(self) -> str:
        return "" if self.met is None else ("met" if self.met else "MISSED")


@dataclass
class Section:
    key: str
    title: str
    rows: list[Row] = field(default_factory=list)
    text: str = ""
    tables: list[tuple[str, pd.DataFrame]] = field(default_factory=list)
    images: list[Path] = field(default_factory=list)
    failed: str | None = None  # the error, when the stage could not run
