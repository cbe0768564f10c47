"""The terminal summary of a run."""
from __future__ import annotations

from .section import Section


def render_text(sections: list[Section]) -> str:
    head = f"{'stage':<22} {'metric':<44} {'ours [95 % CI]':<26} {'n':>5}  {'paper':<14} {'target':<10} verdict"
    lines = [head, "-" * len(head)]
    for s in sections:
        if s.failed:
            lines.append(f"{s.key:<22} FAILED: {s.failed}")
            continue
        for r in s.rows:
            n = "" if r.n is None else str(r.n)
            lines.append(f"{s.key:<22} {r.metric[:44]:<44} {r.ours_text():<26} {n:>5}  {r.paper[:14]:<14} "
                         f"{r.target[:10]:<10} {r.verdict()}")
    return "\n".join(lines)
