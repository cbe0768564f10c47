"""The control stage's evaluator: :class:`TrialEvaluator` collects per-trial rows (``process(row)``) and
``result()`` summarises them as a :class:`ControlResult` (success rate with its Wilson interval, the median
harvest time with its distribution-free interval, final errors, failure counts and each failure's cause,
:func:`attribute`; per_trial.csv). The trials themselves are run by :mod:`tomatovision.control.evaluate`."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..engine import Evaluator, Result

FIELDS = ("trial", "variant", "success", "failure", "detail", "time_s", "harvest_time_s", "steps",
          "switch_ibvs_s", "switch_cut_s", "acquired_s", "switch_observe1_s", "switch_grasp_s", "pos_err_mm", "phi_err_deg", "theta_err_deg",
          "est_err_mm", "growth_angle_deg", "phi0_deg", "theta0_deg", "start_depth_m", "placement", "distance_m",
          "in_view", "blocked_by", "limit_steps", "est_pos_err_mm", "motion_mm", "control_pos_mm", "est_axis_err_deg",
          "motion_axis_deg", "control_axis_deg", "cause")
ATTRIBUTION_KEYS = ("est_pos_err_mm", "motion_mm", "control_pos_mm", "est_axis_err_deg", "motion_axis_deg",
                    "control_axis_deg")
PERCEPTION_CAUSES = ("missed fruit", "position error", "approach direction")
CAUSES = PERCEPTION_CAUSES + ("fruit motion", "out of view", "joint limit", "time limit", "control")
LOST_AXIS_DEG, LOST_POS_MM = 15.0, 10.0  # the sleeve's phi tolerance; 10 mm, the sleeve's x margin
GRASP_EST_MM = 10.0  # the cup's push threshold (cup.py): half of it decides a grasp's cause


def _num(row: dict, key: str) -> float | None:
    v = row.get(key)
    if v is None or v == "":
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def attribute(row: dict) -> str:
    """The cause of a failed trial, read from its record against the ground truth ("" for a success):

    * lost -- ``missed fruit`` when the target was truly in view (in the image, in the sensor's range) while
      perception could not measure it; out of view, ``approach direction`` / ``position error`` when the
      estimate the controller was acting on (PBVS's goal) was ``LOST_AXIS_DEG`` / ``LOST_POS_MM`` or more off
      the truth (it sent the camera away), else ``out of view``;
    * timeout -- ``joint limit`` when a joint was stopped at its limit, else ``position error`` /
      ``approach direction`` when the true errors were inside the tolerances while the estimated position /
      angles were not (perception held the servo back), else ``time limit``;
    * missed -- the largest of the three parts of the failing error (HarvestServo.decompose): the estimate's
      own error (``position error`` for the opening and the blades, ``approach direction`` for the sleeve's
      orientation, set by the estimated phi / theta), the fruit's motion since that measurement (``fruit
      motion``), what the servo and cut left (``control``); a grasp: ``position error`` when its estimate was
      the larger of its estimate's error (against the fruit when the estimate was made: ``position error``) and the
      fruit's motion since (``fruit motion``) when it reaches ``GRASP_EST_MM`` / 2 (half the cup's push
      threshold), else ``control`` (a stem in the path, the approach)."""
    if int(row["success"]):
        return ""
    f = row["failure"]
    if f == "lost":
        if row.get("in_view") not in (False, "False", 0, "0"):
            return "missed fruit"
        if (_num(row, "est_axis_err_deg") or 0.0) >= LOST_AXIS_DEG:
            return "approach direction"
        return "position error" if (_num(row, "est_pos_err_mm") or 0.0) >= LOST_POS_MM else "out of view"
    if f == "timeout":
        if (_num(row, "limit_steps") or 0) > 0:
            return "joint limit"
        return {"position": "position error", "axis": "approach direction"}.get(row.get("blocked_by") or "",
                                                                                "time limit")
    if f != "missed":
        raise ValueError(f"trial {row.get('trial')}: unknown failure {f!r}")
    detail = str(row.get("detail", ""))
    if _num(row, "est_err_mm") is not None:  # a grasp: the estimate's own error, the fruit's motion since
        est = _num(row, "est_pos_err_mm")
        parts = {"position error": _num(row, "est_err_mm") if est is None else est,
                 "fruit motion": _num(row, "motion_mm") or 0.0}
        worst = max(parts, key=lambda k: parts[k])
        return worst if parts[worst] >= GRASP_EST_MM / 2 else "control"
    if _num(row, "est_axis_err_deg") is not None and ("axis" in detail or "tilted" in detail):
        parts = {"approach direction": _num(row, "est_axis_err_deg"), "fruit motion": _num(row, "motion_axis_deg"),
                 "control": _num(row, "control_axis_deg")}
    elif _num(row, "est_pos_err_mm") is not None:
        parts = {"position error": _num(row, "est_pos_err_mm"), "fruit motion": _num(row, "motion_mm"),
                 "control": _num(row, "control_pos_mm")}
    else:
        return "control"
    return max(parts, key=lambda k: parts[k] or 0.0)


def median_ci(values) -> tuple[float | None, list | None]:
    """Median and its distribution-free 95 % interval: the order statistics x_(l), x_(n-l+1) with l the
    2.5 % quantile of Binomial(n, 1/2) (None below 6 values)."""
    v = sorted(float(x) for x in values if x is not None and math.isfinite(float(x)))
    if not v:
        return None, None
    med = round(float(np.median(v)), 3)
    from scipy.stats import binom

    n = len(v)
    lo = int(binom.ppf(0.025, n, 0.5))
    if lo < 1:
        return med, None
    return med, [round(v[lo - 1], 3), round(v[n - lo], 3)]


def causes(rows: list[dict]) -> dict:
    """Failures per cause (:func:`attribute`; a row's own ``cause`` when it has one) and their fractions."""
    cnt: dict[str, int] = {}
    for r in rows:
        if not int(r["success"]):
            c = r.get("cause") or attribute(r)
            cnt[c] = cnt.get(c, 0) + 1
    n = sum(cnt.values())
    order = sorted(cnt, key=lambda c: (-cnt[c], CAUSES.index(c) if c in CAUSES else 99))
    return {"counts": {c: cnt[c] for c in order}, "vocabulary": list(CAUSES), "perception": list(PERCEPTION_CAUSES),
            "fractions": {c: round(cnt[c] / n, 4) for c in order},
            "perception_fraction": round(sum(cnt[c] for c in cnt if c in PERCEPTION_CAUSES) / n, 4) if n else 0.0}


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of k successes in n trials (scipy.stats.binomtest)."""
    if n <= 0:
        raise ValueError("the Wilson interval needs at least one trial")
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def _mean(vals):
    v = [float(x) for x in vals if x is not None and math.isfinite(float(x))]
    return (round(float(np.mean(v)), 4) if v else None), len(v)


def summarise(rows: list[dict]) -> dict:
    """Success rate, Wilson interval, times, final errors, switch times and failure counts of trial rows."""
    n = len(rows)
    if n == 0:
        raise ValueError("no trials to summarise")
    k = sum(r["success"] for r in rows)
    lo, hi = wilson(k, n)
    ok = [r for r in rows if r["success"]]
    out = {"n": n, "successes": k, "success_rate": round(k / n, 4), "ci95": [round(lo, 4), round(hi, 4)]}
    out["mean_time_s"], _ = _mean(r["harvest_time_s"] for r in ok)
    out["median_time_s"], out["median_time_ci95"] = median_ci(r["harvest_time_s"] for r in ok)
    out["mean_servo_time_s"], _ = _mean(r["time_s"] for r in ok)
    out["time_over"] = "successful trials; harvest time = servo time + mechanism time (sleeve stroke / cup)"
    for key in ("pos_err_mm", "phi_err_deg", "theta_err_deg", "est_err_mm", "switch_ibvs_s", "switch_cut_s",
                "acquired_s", "switch_observe1_s", "switch_grasp_s"):
        m, cnt = _mean(r[key] for r in rows)
        if cnt:
            out[f"mean_{key}"] = m
    fails: dict[str, int] = {}
    for r in rows:
        if not r["success"]:
            fails[r["failure"]] = fails.get(r["failure"], 0) + 1
    out["failures"] = fails
    out["causes"] = causes(rows)
    return out


class TrialEvaluator(Evaluator):
    """Collects the per-trial rows (``process(row)``); ``result()`` summarises them (:func:`summarise`)."""

    task = "control"

    def reset(self) -> None:
        self.rows: list[dict] = []

    def process(self, row: dict) -> None:
        self.rows.append(row)

    def result(self) -> "ControlResult":
        return ControlResult(summarise(self.rows), self.rows)


class ControlResult(Result):
    """Trials of one controller: ``metrics`` (success rate with its Wilson interval, times, errors, failures),
    ``rows`` (per_trial.csv); ``save()`` writes both, ``plot()`` success by variant."""

    task = "control"

    def __init__(self, metrics: dict, rows: list[dict]):
        super().__init__(metrics)
        self.rows = rows

    @property
    def success_rate(self) -> float:
        return self.metrics["success_rate"]

    @property
    def ci95(self) -> tuple[float, float]:
        return tuple(self.metrics["ci95"])

    @property
    def n(self) -> int:
        return self.metrics["n"]

    @property
    def paper(self) -> dict:
        return self.metrics.get("paper", {})

    def __str__(self) -> str:
        m = self.metrics
        lo, hi = m["ci95"]
        return (f"{m.get('controller', 'control')}: success {m['successes']}/{m['n']} = {m['success_rate']:.3f} "
                f"[{lo:.3f}, {hi:.3f}], mean harvest time {m.get('mean_time_s')} s, failures {m['failures']}")

    def plot(self, out_dir) -> list[Path]:
        from ..control.plots import plot_success_by_variant

        return [plot_success_by_variant(self.metrics, Path(out_dir) / "plots" / "success_by_variant.png")]

    def save(self, out_dir, plots: bool = True) -> dict[str, Path]:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "per_trial.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=FIELDS)
            w.writeheader()
            w.writerows(self.rows)
        return {"per_trial": out / "per_trial.csv", **super().save(out, plots)}
