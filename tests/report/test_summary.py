"""The summary box (measured, data, verdicts, next steps), the untruncated summary.txt table, control's paper
figure and all-1.000 note, gallery links into the review page."""
import re

import pytest

from tomatovision.control.evaluate import paper_beside
from tomatovision.evaluation.control import ControlResult
from tomatovision.report import Row, Section, render_html, render_text, summarise
from tomatovision.report.control import control_section, paper_text
from tomatovision.report.context import Ctx
from tomatovision.report.summary import render_summary_text
from tomatovision.report.util import gallery_frames

RUN = {"run_id": "r", "split": "test", "config": {"data": "tomato-synth-ci"},
       "dataset": {"name": "tomato-synth-ci", "card": "tomato-synth-ci", "card_match": True}}


def _sections():
    ctx = Ctx("tomato-synth-ci", "test", synthetic=True)
    pose = Section("pose-gt", "Pose", about="pose: phi / theta errors on gt masks, tomato-synth-ci/test (36 frames)")
    pose.rows = [Row("conjugate: phi_mae_deg", 3.12, (2.12, 5.77), 47, target="<= 3", unit="fruits",
                     more=ctx.more_frames(47 / 36), todo="fix phi"),
                 Row("conjugate: theta_mae_deg", 4.59, (3.57, 5.76), 47, target="<= 8"),
                 Row("metric: phi_mae_deg", 33.3, (25.3, 44.9), 47)]  # no target: no verdict
    models = Section("models", "Models", about="models: COCO AP of faster-rcnn on tomato-synth-ci/test (36 images)")
    models.rows = [Row("faster-rcnn: precision @ 0.5", 0.80, None, target=">= 0.96", todo="pick another threshold"),
                   Row("faster-rcnn: fruit box AP50", 0.70, (0.60, 0.80), 156, target=">= 0.90", todo="train it")]
    return [pose, models, Section("control", "control (failed)", failed="RuntimeError: boom")]


def test_summary_counts_orders_and_says_what_to_do():
    sm = summarise(RUN, _sections(), frames=36)
    assert sm.data == "dataset tomato-synth-ci, split test, 36 frames; matches the fingerprint of card tomato-synth-ci"
    assert sm.measured[0].startswith("pose: phi / theta") and len(sm.measured) == 2
    assert sm.counts == {"met": 1, "missed": 2, "undecided": 1, "point value": 1}
    assert [it["status"] for it in sm.items] == ["missed", "missed", "undecided", "met"]
    by = {it["metric"]: it for it in sm.items}
    assert by["faster-rcnn: precision @ 0.5"]["verdict"] == "MISSED (point value)"
    assert by["faster-rcnn: precision @ 0.5"]["next"] == "pick another threshold"
    assert by["faster-rcnn: fruit box AP50"]["next"] == "train it" and by["conjugate: theta_mae_deg"]["next"] == ""
    # 3.12 [2.12, 5.77] against <= 3: undecided; 47 * (1.825 / 0.12)^2 = 10871 fruits, 1.31 per frame
    nxt = by["conjugate: phi_mae_deg"]["next"]
    assert nxt.startswith("the interval spans the target: about 10871 fruits would decide it")
    assert "about 8327 test frames" in nxt and "`tomatovision synth --out data/more --frames 55514 --seed 1`" in nxt
    assert sm.notes == ["control failed: RuntimeError: boom"]
    text = render_summary_text(sm)
    assert "verdicts: 1 met, 2 missed, 1 undecided (1 decided by the point value: no interval)" in text
    assert "undecided when it spans the target" in text and "55514" in text


def test_summary_box_heads_the_page_with_commands_as_code():
    secs = _sections()
    page = render_html("t", RUN, secs, summarise(RUN, secs, 36))
    assert page.index('id=summary') < page.index("<nav>")
    assert "<td class=undecided>undecided</td>" in page and "<td class=missed>MISSED (point value)</td>" in page
    cmd = "tomatovision synth --out data/more --frames 55514 --seed 1"
    assert "<code>" + " ".join(f"<span>{w}</span>" for w in cmd.split()) + "</code>" in page
    assert "3 met" not in page and "1 met, 2 missed, 1 undecided" in page


def test_summary_txt_cuts_nothing():
    long_metric = "best (sphere-ransac/mask) median error mm, 0.15-0.5 m, fruits every method answered, " * 2
    s = Section("position-a-very-long-mask-source-name", "p")
    s.rows = [Row(long_metric.strip(), 872799.17, (7.68, 872799.17), 54, paper="16.3-40.6 mm (mean), bbox-mean/box",
                  target="<= 5")]
    text = render_text([s])
    lines = text.splitlines()
    head, rule = lines[:2]

    def column(name, nxt, rows):  # a column's cells, continuation lines joined
        a, b = head.index(name), head.index(nxt)
        return " ".join(" ".join(line[a:b].split()) for line in rows).strip()

    first = lines[2:]
    assert column("metric", "ours", first) == " ".join(long_metric.split())  # every word, on continuation lines
    assert column("paper", "target", first) == "16.3-40.6 mm (mean), bbox-mean/box"
    assert "872799.170 [7.680, 872799.170]" in first[0] and first[0].startswith("position-a-very-long-mask-source-name")
    assert first[0].endswith("<= 5    MISSED") and len(first) == 3  # two continuation lines
    s.rows = [Row("x", 1.0, paper="center 12/12, lateral 12/12")]
    assert "center 12/12, lateral 12/12" in render_text([s])
    assert len(rule) == len(head) and all(len(line) <= len(head) for line in text.splitlines())


def _control(ctrl, rate, n=8, set_name="growth-angle"):
    m = {"controller": ctrl, "n": n, "success_rate": rate, "ci95": [0.676 if rate == 1 else 0.3, 1.0], "mode": "fast",
         "mean_time_s": 6.5, "by_variant": {"30": {"success_rate": rate, "n": n}}, "failures": {}}
    m["paper"] = paper_beside(ctrl, set_name, m)
    return ControlResult(m, [])


def test_paper_figure_only_beside_the_controller_it_reports(tmp_path):
    assert paper_beside("pbvs", "growth-angle", {})["note"].endswith("none for pbvs")
    assert "overall" not in paper_beside("ibvs-fuzzy", "growth-angle", {})
    sec = control_section({"pbvs": {"oracle": _control("pbvs", 1.0)},
                           "hvsc-fuzzy": {"oracle": _control("hvsc-fuzzy", 1.0)}}, tmp_path)
    assert [(r.metric, r.paper) for r in sec.rows] == [("pbvs / oracle: success rate", "-"),
                                                       ("hvsc-fuzzy / oracle: success rate", "0.9625")]
    assert sec.rows[1].verdict() == "undecided" and sec.rows[0].verdict() == ""
    assert "--trials 132" in sec.rows[1].more(132)
    grasp = {"by_placement": {"center": {"paper_hits": [10, 12]}, "lateral": {"paper_hits": [0, 12]}}}
    assert paper_text("l1va", grasp) == "center 10/12, lateral 0/12"


def test_a_note_when_every_controller_scores_one(tmp_path):
    perfect = control_section({"pbvs": {"oracle": _control("pbvs", 1.0)},
                               "hvsc-fuzzy": {"oracle": _control("hvsc-fuzzy", 1.0)}}, tmp_path)
    assert perfect.notes and perfect.notes[0].startswith("every controller scored 1.000 (95 % lower bounds down to "
                                                         "0.676): these trials are too easy to tell them apart")
    assert "--sweep noise --sweep handeye" in perfect.notes[0] and perfect.text == perfect.notes[0]
    mixed = control_section({"pbvs": {"oracle": _control("pbvs", 0.875)},
                             "hvsc-fuzzy": {"oracle": _control("hvsc-fuzzy", 1.0)}}, tmp_path)
    alone = control_section({"hvsc-fuzzy": {"oracle": _control("hvsc-fuzzy", 1.0)}}, tmp_path)
    assert mixed.notes == [] and alone.notes == []


def test_gallery_tiles_link_into_the_review_page(tmp_path):
    png = tmp_path / "gallery_cap-mean_mask.png"
    other = tmp_path / "error_histograms.png"
    for p in (png, other):
        p.write_bytes(b"\x89PNG\r\n\x1a\n")
    frames = gallery_frames([png, other], {"cap-mean/mask": [{"image_id": 93}, {"image_id": 7}]})
    assert frames == {png: [93, 7]}
    s = Section("position-gt", "p", images=[png, other], frames=frames, review="tomato-synth-ci")
    page = render_html("t", RUN, [s])
    assert '<a href="http://127.0.0.1:8765/#frame=93">1: frame 93</a>' in page
    assert '<a href="http://127.0.0.1:8765/#frame=7">2: frame 7</a>' in page
    assert page.count("<code>tomatovision review tomato-synth-ci</code>") == 1  # only the gallery's caption
    assert re.search(r"id=lightbox", page) and "addEventListener('click'" in page


def test_bad_target_text_is_a_clear_error():
    with pytest.raises(ValueError, match="target '~ 3'"):
        Row("x", 1.0, target="~ 3").verdict()
