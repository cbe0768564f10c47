"""The summary box at the top of a report: what was measured, on which data, the verdicts, the next steps."""
from __future__ import annotations

from dataclasses import dataclass, field

from .section import Section
from .verdict import MET, MISSED, UNDECIDED, n_to_decide

RULE = ("verdicts from the 95 % interval: met when the whole interval is on the target's side, missed when the "
        "whole interval is on the other side, undecided when it spans the target; '(point value)': the figure has "
        "no interval, so its point value decides")
ORDER = {MISSED: 0, UNDECIDED: 1, MET: 2}


@dataclass
class Summary:
    data: str
    measured: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    items: list[dict] = field(default_factory=list)  # stage, metric, ours, n, target, verdict, status, next
    notes: list[str] = field(default_factory=list)


def next_step(row, status: str) -> str:
    """A missed row's todo; for an undecided one, about how many observations would decide it and where from."""
    if status == MISSED:
        return row.todo or "-"
    if status != UNDECIDED:
        return ""
    k = n_to_decide(row.ours, row.ci, row.n, row.target)
    if k is None or row.more is None:
        return f"the interval spans the target: more {row.unit} narrow it"
    return f"the interval spans the target: about {k} {row.unit} would decide it: {row.more(k)}"


def data_line(run: dict, frames: int | None = None) -> str:
    """``dataset tomato-synth-ci, split test, 36 frames; matches its card's fingerprint``."""
    ds = run.get("dataset") or {}
    name = (run.get("config") or {}).get("data") or ds.get("name") or "?"
    s = f"dataset {name}, split {run.get('split') or '?'}" + ("" if frames is None else f", {frames} frame{'' if frames == 1 else 's'}")
    if ds.get("card_match") is True:
        s += f"; matches the fingerprint of card {ds.get('card')}"
    elif ds.get("card_match") is False:
        s += f"; does NOT match the fingerprint of card {ds.get('card')}"
    return s


def summarise(run: dict, sections: list[Section], frames: int | None = None) -> Summary:
    """The Summary of ``sections`` (every figure with a target, worst first; failed stages as notes)."""
    out = Summary(data_line(run, frames), [s.about for s in sections if s.about])
    for s in sections:
        if s.failed:
            out.notes.append(f"{s.key} failed: {s.failed}")
        out.notes += s.notes
        for r in s.rows:
            v = r.judged
            if v is None:
                continue
            out.counts[v.status] = out.counts.get(v.status, 0) + 1
            if v.rule == "point value":
                out.counts["point value"] = out.counts.get("point value", 0) + 1
            out.items.append({"stage": s.key, "metric": r.metric, "ours": r.ours_text(), "n": r.n, "target": r.target,
                              "verdict": v.text(), "status": v.status, "next": next_step(r, v.status)})
    out.items.sort(key=lambda it: ORDER[it["status"]])
    return out


def counts_text(sm: Summary) -> str:
    c = sm.counts
    s = f"{c.get(MET, 0)} met, {c.get(MISSED, 0)} missed, {c.get(UNDECIDED, 0)} undecided"
    return s + (f" ({c['point value']} decided by the point value: no interval)" if c.get("point value") else "")


def render_summary_text(sm: Summary) -> str:
    """The box as plain text (summary.txt's head): nothing cut, long lines wrapped."""
    from textwrap import wrap

    lines = ["SUMMARY", f"data: {sm.data}", "measured:", *(f"  - {m}" for m in sm.measured),
             f"verdicts: {counts_text(sm)}", *wrap(RULE, 110, initial_indent="  ", subsequent_indent="  ", break_long_words=False)]
    for it in sm.items:
        n = "" if it["n"] is None else f"n={it['n']}, "
        lines.append(f"  {it['verdict']:<24} {it['stage']}: {it['metric']} = {it['ours']} ({n}target {it['target']})")
        if it["next"]:
            lines += wrap(f"next: {it['next']}", 110, initial_indent=" " * 27, subsequent_indent=" " * 33,
                          break_on_hyphens=False, break_long_words=False)
    for note in sm.notes:
        lines += wrap(f"note: {note}", 110, subsequent_indent="      ", break_on_hyphens=False, break_long_words=False)
    return "\n".join(lines)
