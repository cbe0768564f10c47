"""A self-contained ``index.html`` (inline CSS, plots embedded as base64): opens from disk with no server."""
from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path

from .section import Section
from .summary import RULE, Summary, counts_text

REVIEW_URL = "http://127.0.0.1:8765/#frame="  # tomatovision review's page (its default port) opens that frame

CSS = """
body{font:14px/1.45 system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;color:#1d2327;background:#f6f7f7}
header{background:#1f3d2b;color:#fff;padding:18px 28px}header h1{margin:0;font-size:22px}
header p{margin:4px 0 0;opacity:.85}main{padding:8px 28px 40px;max-width:1200px}
section{background:#fff;border:1px solid #dcdcde;border-radius:6px;margin:18px 0;padding:14px 18px}
h2{margin:0 0 10px;font-size:18px;color:#1f3d2b}table{border-collapse:collapse;margin:8px 0;font-size:13px}
th,td{border-bottom:1px solid #e6e6e6;padding:4px 10px;text-align:left;vertical-align:top}
th{background:#f0f2f1}td.num{font-variant-numeric:tabular-nums;text-align:right}
.met{color:#1a7f37;font-weight:600}.missed{color:#c62828;font-weight:600}.fail{color:#c62828}
.imgs{display:flex;flex-wrap:wrap;gap:12px}.imgs figure{margin:0;max-width:560px}
.imgs img{max-width:100%;border:1px solid #e6e6e6}figcaption{font-size:12px;color:#555}
pre{background:#f6f7f7;padding:8px;overflow:auto;font-size:12px}nav a{margin-right:12px;color:#1f3d2b}
.warn{background:#fdecea;border:1px solid #c62828;color:#8e1c1c;border-radius:6px;padding:8px 12px;margin:12px 0}
.undecided{color:#a15c00;font-weight:600}.summary{border:2px solid #1f3d2b}.summary ul{margin:4px 0}
.summary td{max-width:520px}.summary td.num,.summary td.t{white-space:nowrap}.note{background:#fff8e1;border-left:4px solid #a15c00;padding:6px 10px}
code{background:#f0f2f1;padding:0 3px;border-radius:3px;font-size:12px}code span{white-space:nowrap}.rule{font-size:12px;color:#555}
.imgs img{cursor:zoom-in}.frames a{margin-right:6px;white-space:nowrap}
#lightbox{display:none;position:fixed;inset:0;background:rgba(0,0,0,.85);z-index:10;overflow:auto;cursor:zoom-out}
#lightbox.open{display:flex;align-items:center;justify-content:center}#lightbox.full{display:block}
#lightbox img{width:96vw;height:94vh;object-fit:contain;cursor:zoom-in}
#lightbox.full img{width:auto;height:auto;object-fit:none;cursor:zoom-out;background:#fff}
#lightbox button{position:fixed;top:8px;right:12px;font-size:22px;line-height:1;padding:2px 10px;cursor:pointer}
"""
# A report image opens enlarged (scaled to fit the window) on click; a click on it shows it at its own size, a
# click beside it, the close button or Escape closes it. Plain JS, nothing fetched.
LIGHTBOX = """<div id=lightbox role=dialog aria-label="enlarged image"><button type=button aria-label=close>&times;</button>
<img alt=""></div><script>
(function(){var lb=document.getElementById('lightbox'),big=lb.querySelector('img');
function close(){lb.className='';big.removeAttribute('src');}
document.querySelectorAll('.imgs img').forEach(function(im){im.addEventListener('click',function(){
big.src=im.src;big.alt=im.alt;lb.className='open';});});
big.addEventListener('click',function(e){e.stopPropagation();lb.classList.toggle('full');});
lb.addEventListener('click',close);
document.addEventListener('keydown',function(e){if(e.key==='Escape'&&lb.className)close();});})();
</script>"""


def _code(text: str) -> str:
    """``text`` escaped, with `backquoted` commands as <code> (lines break between words, not at hyphens)."""
    def words(m):
        return "<code>" + " ".join(f"<span>{w}</span>" for w in m.group(1).split(" ")) + "</code>"

    return re.sub(r"`([^`]+)`", words, html.escape(text))



def provenance_lines(run: dict) -> tuple[list[str], list[str]]:
    """(facts, warnings) about the run's dataset and environment: card match, lock file."""
    ds, env = run.get("dataset", {}), run.get("environment", {})
    facts, warns = [], []
    if ds.get("card_match") is True:
        facts.append(f"dataset matches the fingerprint of card {ds.get('card')} (labels sha256 "
                     f"{str(ds.get('labels_sha256'))[:12]})")
    elif ds.get("card_match") is False:
        warns.append(f"the dataset does not match the fingerprint of its card {ds.get('card')!r}: these figures "
                     f"are not the benchmark's ({ds.get('verify', '')})")
    elif ds:
        facts.append(f"dataset not built from a card with a fingerprint (labels sha256 "
                     f"{str(ds.get('labels_sha256'))[:12]})")
    if env.get("matches_lock") is True:
        facts.append(f"packages match {env.get('lock_file')} (sha256 {str(env.get('lock_sha256'))[:12]})")
    elif env.get("matches_lock") is False:
        warns.append(f"{len(env.get('differs', []))} installed packages differ from {env.get('lock_file')}: "
                     f"{', '.join(env.get('differs', [])[:5])}")
    return facts, warns


def _frame_links(frames: list, review: str) -> str:
    """The review page's link per gallery tile, and which command serves that page."""
    links = " ".join(f'<a href="{REVIEW_URL}{html.escape(str(i), quote=True)}">{k}: frame {html.escape(str(i))}</a>'
                     for k, i in enumerate(frames, 1))
    return (f'<br><span class=frames>Tiles in the review page (serve it first: '
            f'<code>tomatovision review {html.escape(review or "DATA")}</code>): {links}</span>')


def _img(path: Path, frames: list | None = None, review: str = "") -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    links = _frame_links(frames, review) if frames else ""
    return (f'<figure><img alt="{html.escape(Path(path).stem)}" title="click to enlarge" '
            f'src="data:image/png;base64,{data}"><figcaption>{html.escape(Path(path).stem)}{links}</figcaption>'
            f"</figure>")


def render_summary(sm: Summary) -> str:
    """The summary box: data, what was measured, verdict counts and the rule, each verdict with its next step."""
    rows = "".join(f"<tr><td class={it['status']}>{html.escape(it['verdict'])}</td><td>{html.escape(it['stage'])}</td>"
                   f"<td>{html.escape(it['metric'])}</td><td class=num>{html.escape(it['ours'])}</td>"
                   f"<td class=num>{'' if it['n'] is None else it['n']}</td><td class=t>{html.escape(it['target'])}</td>"
                   f"<td>{_code(it['next'])}</td></tr>" for it in sm.items)
    table = ("<table><tr><th>verdict</th><th>stage</th><th>metric</th><th>ours [95 % CI]</th><th>n</th>"
             f"<th>target</th><th>next step</th></tr>{rows}</table>") if rows else "<p>No figure has a target.</p>"
    measured = "".join(f"<li>{html.escape(m)}</li>" for m in sm.measured)
    notes = "".join(f"<p class=note>{_code(n)}</p>" for n in sm.notes)
    return (f'<section id=summary class=summary><h2>Summary</h2><p><b>Data:</b> {html.escape(sm.data)}</p>'
            f"<p><b>Measured:</b></p><ul>{measured}</ul><p><b>Verdicts:</b> {html.escape(counts_text(sm))}"
            f"<br><span class=rule>{html.escape(RULE)}</span></p>{table}{notes}</section>")


def _rows(sec: Section) -> str:
    if not sec.rows:
        return ""
    out = ["<table><tr><th>metric</th><th>ours [95 % CI]</th><th>n</th><th>paper</th><th>target</th>"
           "<th>verdict</th></tr>"]
    for r in sec.rows:
        v = r.judged
        cls = "" if v is None else v.status
        out.append(f"<tr><td>{html.escape(r.metric)}</td><td class=num>{html.escape(r.ours_text())}</td>"
                   f"<td class=num>{'' if r.n is None else r.n}</td><td>{html.escape(r.paper)}</td>"
                   f"<td>{html.escape(r.target)}</td><td class={cls}>{r.verdict()}</td></tr>")
    out.append("</table>")
    return "".join(out)


def render_html(title: str, run: dict, sections: list[Section], summary: Summary | None = None) -> str:
    """The whole page: run facts, the summary box, one section per stage (headline rows, tables, text, plots)."""
    nav = " ".join(f'<a href="#{s.key}">{html.escape(s.title)}</a>' for s in sections)
    body = []
    for s in sections:
        part = [f'<section id="{s.key}"><h2>{html.escape(s.title)}</h2>']
        if s.failed:
            part.append(f'<p class=fail>This stage failed: {html.escape(s.failed)}</p>')
        part.append(_rows(s))
        for caption, df in s.tables:
            part.append(f"<h3>{html.escape(caption)}</h3>{df.to_html(border=0, na_rep='-', float_format='%.3f')}")
        if s.text:
            part.append(f"<pre>{html.escape(s.text)}</pre>")
        if s.images:
            part.append('<div class="imgs">' + "".join(_img(p, s.frames.get(p), s.review) for p in s.images
                                                       if Path(p).is_file()) + "</div>")
        part.append("</section>")
        body.append("".join(part))
    ds = run.get("dataset", {})
    facts = [("run", run.get("run_id")), ("version", run.get("version")), ("started", run.get("started")),
             ("seconds", run.get("seconds")), ("dataset", ds.get("name")), ("split", run.get("split")),
             ("annotations sha256", (ds.get("sha256") or "")[:16] + "…")]
    line = " · ".join(f"{k}: {html.escape(str(v))}" for k, v in facts if v not in (None, "…"))
    prov, warns = provenance_lines(run)
    line += "".join(f"<br>{html.escape(f)}" for f in prov)
    banner = "".join(f'<div class="warn">warning: {html.escape(w)}</div>' for w in warns)
    config = html.escape(json.dumps(run.get("config", {}), indent=1, default=str))
    return (f"<!doctype html><html lang=en><head><meta charset=utf-8><title>{html.escape(title)}</title>"
            f"<style>{CSS}</style></head><body><header><h1>{html.escape(title)}</h1>"
            f"<p>{line}</p></header><main>{banner}{'' if summary is None else render_summary(summary)}"
            f"<nav>{nav}</nav>" + "".join(body) + f"<section><h2>Run config</h2><pre>{config}</pre></section></main>"
            f"{LIGHTBOX}</body></html>")
