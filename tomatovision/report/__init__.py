"""Reports of an evaluation run: sections with headline rows (ours beside the papers'), tables and plots,
rendered as a terminal table and a self-contained ``index.html``."""
from .section import Row, Section
from .html import render_html
from .text import render_text

__all__ = ["Row", "Section", "render_html", "render_text"]
