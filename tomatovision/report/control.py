"""The control stage's report section: success rates, the paper's figure only on the controller it reports."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from . import steps
from .section import Row, Section
from .util import pngs

TARGET = ("hvsc-fuzzy", "oracle", 0.96)  # (controller, perception, success rate): the first paper's 96.25 %


def paper_text(ctrl: str, paper: dict) -> str:
    """The paper's figure for ``ctrl`` ("-" where the paper reports none for it)."""
    if paper.get("controller", ctrl) != ctrl:
        return "-"
    if isinstance(paper.get("overall"), dict) and paper["overall"].get("paper") is not None:
        return f"{paper['overall']['paper']}"
    hits = {v: d.get("paper_hits") for v, d in (paper.get("by_placement") or {}).items() if d.get("paper_hits")}
    return ", ".join(f"{v} {h[0]}/{h[1]}" for v, h in hits.items()) or "-"


def all_perfect_note(rows: list[dict]) -> str:
    """A note when every controller (two or more) scored 1.000: the trials cannot tell them apart."""
    if len({r["controller"] for r in rows}) < 2 or any(r["success_rate"] != 1.0 for r in rows):
        return ""
    lows = min(r["ci_low"] for r in rows)
    names = list(dict.fromkeys(r["controller"] for r in rows))
    return (f"every controller scored 1.000 (95 % lower bounds down to {lows:.3f}): these trials are too easy to "
            f"tell them apart. Harder trials, for each of {', '.join(names)}: `tomatovision evaluate control "
            f"--controller {names[0]} --sweep noise --sweep handeye --keep-path-occluders --trials 100 --out "
            f"reports/{names[0]}-hard` (depth noise up to 32 x, hand-eye errors up to 3 deg, occluders kept).")


def control_section(control: dict, root: Path) -> Section:
    """``control[controller][perception]``: a ControlResult."""
    sec = Section("control", "Control: harvest success in the kinematic simulation")
    rows = []
    for ctrl, per in control.items():
        for perception, res in per.items():
            r = res.metrics
            tgt = f">= {TARGET[2]}" if (ctrl, perception) == TARGET[:2] else ""
            sec.rows.append(Row(f"{ctrl} / {perception}: success rate", res.success_rate, res.ci95, res.n,
                                paper_text(ctrl, res.paper), tgt, todo=steps.control(ctrl, perception, res.n),
                                more=lambda n, c=ctrl, p=perception: steps.more_trials(c, p, n), unit="trials"))
            rows.append({"controller": ctrl, "perception": perception, "success_rate": res.success_rate,
                         "ci_low": res.ci95[0], "n": r.get("n"), "mean_time_s": r.get("mean_time_s"),
                         "failures": r.get("failures"), "episodes_per_min": r.get("episodes_per_min")})
    if rows:
        sec.tables.append(("per controller", pd.DataFrame(rows)))
        first = next(iter(next(iter(control.values())).values())).metrics
        perceptions = ", ".join(dict.fromkeys(p for v in control.values() for p in v))
        sec.about = (f"control: harvest success of {', '.join(control)} ({perceptions} perception), "
                     f"{first.get('n')} simulated trials each ({first.get('mode')} mode)")
    note = all_perfect_note(rows)
    if note:
        sec.text, sec.notes = note, [note]
    sec.images = pngs(root / "control")
    return sec
