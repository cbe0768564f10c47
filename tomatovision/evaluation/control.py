"""The control stage's evaluator: :class:`TrialEvaluator` collects per-trial rows (``process(row)``) and
``result()`` summarises them as a :class:`ControlResult` (success rate with its Wilson interval, times, final
errors, failure counts; per_trial.csv). The trials themselves are run by :mod:`tomatovision.control.evaluate`."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..engine import Evaluator, Result

FIELDS = ("trial", "variant", "success", "failure", "detail", "time_s", "harvest_time_s", "steps",
          "switch_ibvs_s", "switch_cut_s", "acquired_s", "switch_observe1_s", "switch_grasp_s", "pos_err_mm", "phi_err_deg", "theta_err_deg",
          "est_err_mm", "growth_angle_deg", "phi0_deg", "theta0_deg", "start_depth_m", "placement", "distance_m")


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
