"""The terminal summary of a run: one line per headline figure; nothing is cut (long cells wrap onto
continuation lines, the other columns widen to their longest cell)."""
from __future__ import annotations

from textwrap import wrap

from .section import Section

WRAP = {"metric": 64, "paper": 32}  # cells longer than this wrap; every other column widens instead
HEAD = ("stage", "metric", "ours [95 % CI]", "n", "paper", "target", "verdict")


def _cells(key: str, r) -> list[str]:
    return [key, r.metric, r.ours_text(), "" if r.n is None else str(r.n), r.paper, r.target, r.verdict()]


def _lines(cells: list[str], widths: list[int]) -> list[str]:
    parts = [wrap(c, WRAP[h], break_long_words=False, break_on_hyphens=False) or [""] if h in WRAP else [c]
             for h, c in zip(HEAD, cells)]
    out = []
    for k in range(max(len(p) for p in parts)):
        row = [(p[k] if k < len(p) else "") for p in parts]
        out.append("  ".join((c.rjust(w) if h == "n" else c.ljust(w)) for h, c, w in zip(HEAD, row, widths)).rstrip())
    return out


def render_text(sections: list[Section]) -> str:
    rows = [(s, _cells(s.key, r)) for s in sections if not s.failed for r in s.rows]
    widths = [len(h) for h in HEAD]
    for _, cells in rows:
        for i, (h, c) in enumerate(zip(HEAD, cells)):
            widths[i] = max(widths[i], min(len(c), WRAP[h]) if h in WRAP else len(c))
    head = "  ".join(h.rjust(w) if h == "n" else h.ljust(w) for h, w in zip(HEAD, widths)).rstrip()
    lines = [head, "-" * len(head)]
    for s in sections:
        if s.failed:
            lines.append(f"{s.key.ljust(widths[0])}  FAILED: {s.failed}")
            continue
        for r in s.rows:
            lines += _lines(_cells(s.key, r), widths)
    return "\n".join(lines)
