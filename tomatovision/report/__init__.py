"""Reports of an evaluation run: sections with headline rows (ours beside the papers'), tables and plots, a
summary box (what was measured, verdicts from the intervals, next steps), rendered as a terminal table and a
self-contained ``index.html``."""
from .section import Row, Section
from .html import render_html
from .summary import Summary, summarise
from .text import render_text
from .verdict import Verdict, judge

__all__ = ["Row", "Section", "Summary", "Verdict", "judge", "render_html", "render_text", "summarise"]
