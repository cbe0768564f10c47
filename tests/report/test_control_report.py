"""The control section: per controller and perception (the model in the loop included) success and median time
with intervals, the failure-cause table, which intervals do not overlap and the costliest perception error."""
from __future__ import annotations

from tomatovision.control.evaluate import paper_beside
from tomatovision.evaluation.control import CAUSES, PERCEPTION_CAUSES, ControlResult
from tomatovision.report.control import control_section
from tomatovision.report.text import render_text


def _res(ctrl, k, n, causes, median, ci, conditions="greenhouse", mode="fast"):
    m = {"controller": ctrl, "n": n, "successes": k, "success_rate": round(k / n, 4), "mode": mode,
         "conditions": conditions, "mean_time_s": median, "median_time_s": median, "median_time_ci95": ci,
         "by_variant": {"30": {"success_rate": k / n, "n": n}}, "failures": {},
         "causes": {"counts": causes, "vocabulary": list(CAUSES), "perception": list(PERCEPTION_CAUSES),
                    "fractions": {}, "perception_fraction": 0.0}}
    from tomatovision.evaluation.control import wilson

    m["ci95"] = [round(x, 4) for x in wilson(k, n)]
    m["paper"] = paper_beside(ctrl, "growth-angle", m)
    return ControlResult(m, [])


def test_the_table_of_controllers_causes_and_separation(tmp_path):
    control = {
        "pbvs": {"estimators": _res("pbvs", 60, 100, {"approach direction": 30, "time limit": 10}, 6.7, [6.6, 6.8]),
                 "model:two-stage": _res("pbvs", 5, 12, {"approach direction": 4, "missed fruit": 3}, 6.9,
                                         [6.5, 7.4], mode="render")},
        "hvsc-fuzzy": {"estimators": _res("hvsc-fuzzy", 92, 100, {"missed fruit": 5, "time limit": 3}, 7.6,
                                          [7.1, 8.0]),
                       "oracle": _res("hvsc-fuzzy", 95, 100, {"time limit": 5}, 7.5, [7.0, 7.9])},
    }
    sec = control_section(control, tmp_path)
    metrics = [r.metric for r in sec.rows]
    assert metrics == ["pbvs / estimators: success rate", "pbvs / two-stage in the loop: success rate",
                       "hvsc-fuzzy / estimators: success rate", "hvsc-fuzzy / oracle: success rate"]
    assert [r.paper for r in sec.rows] == ["-", "-", "0.9625", "0.9625"]  # the paper's figure: its controller only
    assert sec.rows[3].target == ""  # the paper's >= 0.96 is a lab figure: no verdict under greenhouse conditions
    assert "--mode render --model two-stage --conditions greenhouse" in sec.rows[1].todo
    names = [t[0] for t in sec.tables]
    assert names == ["per controller", "failure causes (fraction of each row's failures)"]
    table = sec.tables[0][1]
    assert list(table["perception"]) == ["estimators", "two-stage in the loop", "estimators", "oracle"]
    assert table.loc[0, "main_cause"] == "approach direction" and table.loc[0, "time_hi"] == 6.8
    fr = sec.tables[1][1]
    assert fr.loc[0, "approach direction"] == 0.75 and fr.loc[1, "missed fruit"] == round(3 / 7, 3)
    assert "estimators: success hvsc-fuzzy 0.920 above pbvs 0.600; median harvest time pbvs 6.70 s faster than " \
        "hvsc-fuzzy 7.60 s" in sec.text
    # approach direction: 34 of the 55 failures with estimated perception (the oracle row's do not count)
    assert sec.notes == ["The perception error that costs the most harvests: approach direction -- 34 of the 55 "
                         "failures (62%) in 212 trials with estimated perception (the others: time limit 13, "
                         "missed fruit 8)."]
    assert "two-stage in the loop" in render_text([sec])


def test_lab_rows_keep_the_papers_target_and_overlapping_intervals_say_so(tmp_path):
    control = {"hvsc": {"oracle": _res("hvsc", 10, 10, {}, 6.0, [5.9, 6.1], conditions="lab")},
               "hvsc-fuzzy": {"oracle": _res("hvsc-fuzzy", 9, 10, {"time limit": 1}, 6.1, [5.8, 6.3],
                                             conditions="lab")}}
    sec = control_section(control, tmp_path)
    assert sec.rows[1].target == ">= 0.96"
    assert "oracle: the success and time intervals of 2 controllers all overlap" in sec.text
    assert sec.notes == []  # no perception error among the failures
