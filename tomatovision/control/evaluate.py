"""``tomatovision evaluate control``: Monte Carlo trials of a controller or grasp procedure on a scenario set,
with success rates (95 % Wilson intervals), times, final errors, switch times, the papers' figures beside
ours, plots of an example episode, and sweeps over depth-noise level and start distance.

Outputs in ``out``: ``per_trial.csv`` (one row per trial), ``metrics.json`` (``success_rate``, ``ci95``,
``mean_time_s`` and the rest), ``plots/*.png``, and ``sweep_noise.csv`` / ``sweep_distance.csv`` /
``sweep_handeye.csv`` when swept.
"""
from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..engine import Evaluator, Job, Result, execute
from ..environment import environment_record
from .episode_factory import CONTROLLERS, TrialConfig, default_set, run_trial
from .scenarios import scenario_set
from .sim import MODES, PERCEPTIONS

PAPER = {
    "growth-angle": {
        "source": "hybrid-visual-servo-cherry-tomato.txt, sec. 4.3 and Conclusions (fuzzy HVSC, UR5, D435i)",
        "success_rate": {"30": 1.0, "45": 0.945, "60": 0.892}, "overall_success_rate": 0.9625,
        "mean_time_s": 9.40,
        "note": "96.25 % is the paper's overall figure over random pose angles, not the mean of the three cases",
    },
    "grasp": {
        "source": "soft-gripper-faster-rcnn-sphere-fit.txt, Table II (UR10e, D405, 12 trials per cell)",
        "hits": {"l1va": {"center": [10, 12], "lateral": [0, 12]}, "l2va": {"center": [12, 12], "lateral": [12, 12]},
                 "b2va": {"center": [12, 12], "lateral": [12, 12]}},
    },
}
PAPER_CONTROLLER = "hvsc-fuzzy"  # the one harvesting controller the first paper reports figures for
NOISE_SCALES = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0)
HANDEYE_DEG = (0.0, 0.5, 1.0, 2.0, 3.0)
SWEEPS = ("noise", "distance", "handeye")
DISTANCE_BINS = {"growth-angle": ((0.28, 0.35), (0.35, 0.45), (0.45, 0.55), (0.55, 0.65)),
                 "grasp": ((0.25, 0.35), (0.35, 0.45), (0.45, 0.55), (0.55, 0.65), (0.65, 0.75))}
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


def _r(x, nd=4):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else round(float(x), nd)


def trial_row(k: int, variant: str, sc, out) -> dict:
    """One per_trial.csv row."""
    f, m, s = out.final, sc.meta, out.switch_times
    pos = f.get("pos_err_m")
    return {"trial": k, "variant": variant, "success": int(out.success), "failure": out.failure,
            "detail": out.detail, "time_s": _r(out.time_s, 3), "harvest_time_s": _r(out.harvest_time_s, 3),
            "steps": out.steps, "switch_ibvs_s": _r(s.get("ibvs"), 3), "switch_cut_s": _r(s.get("cut"), 3),
            "acquired_s": _r(s.get("move-view", s.get("move-pregrasp")), 3),
            "switch_observe1_s": _r(s.get("observe1"), 3), "switch_grasp_s": _r(s.get("grasp"), 3), "pos_err_mm": _r(None if pos is None else 1000 * pos, 2),
            "phi_err_deg": _r(f.get("phi_err_deg"), 2), "theta_err_deg": _r(f.get("theta_err_deg"), 2),
            "est_err_mm": _r(None if f.get("est_err_m") is None else 1000 * f["est_err_m"], 2),
            "growth_angle_deg": m.get("growth_angle_deg"), "phi0_deg": _r(m.get("phi0_deg"), 2),
            "theta0_deg": _r(m.get("theta0_deg"), 2), "start_depth_m": _r(m.get("start_depth_m"), 3),
            "placement": m.get("placement"), "distance_m": _r(m.get("distance_m"), 3)}


def _one(cfg: TrialConfig, set_name: str, seed: int, variant: str, k: int) -> dict:
    sc, ep, out = run_trial(cfg, set_name, variant, seed, k)
    return trial_row(k, variant, sc, out)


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
        from .plots import plot_success_by_variant

        return [plot_success_by_variant(self.metrics, Path(out_dir) / "plots" / "success_by_variant.png")]

    def save(self, out_dir, plots: bool = True) -> dict[str, Path]:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "per_trial.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=FIELDS)
            w.writeheader()
            w.writerows(self.rows)
        return {"per_trial": out / "per_trial.csv", **super().save(out, plots)}


@dataclass
class TrialJob(Job):
    """Control trials ``(set, seed, variant, k)`` run with ``cfg``, each row fed to the evaluators."""

    cfg: TrialConfig
    trials: list[tuple]
    evaluators: list
    clock: dict
    progress: bool = False

    def __len__(self) -> int:
        return len(self.trials)

    def run(self, start: int, stop: int) -> None:
        from tqdm import tqdm

        for j in tqdm(self.trials[start:stop], disable=not self.progress, desc=self.cfg.controller):
            t0 = time.perf_counter()
            row = _one(self.cfg, *j)
            self.clock["trials_s"] += time.perf_counter() - t0
            for e in self.evaluators:
                e.process(row)


def run_trials(cfg: TrialConfig, set_name: str, trials: int, seed: int, *, workers: int = 1,
               progress: bool = False, engine: str = "local", address: str | None = None) -> list[dict]:
    """Rows of ``trials`` trials (deterministic for a seed, whatever ``workers`` and ``engine``)."""
    jobs = [(set_name, seed, v, k) for v, k in scenario_set(set_name, trials, seed)]
    serial = engine == "local" and (workers <= 1 or len(jobs) <= 1)
    job = TrialJob(cfg if serial else replace(cfg, arms={}),  # the arm cache does not pickle
                   jobs, [TrialEvaluator()], {"trials_s": 0.0}, progress)
    (ev,), _, _ = execute(job, workers=workers, engine=engine, address=address)
    return ev.rows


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


def evaluate(controller: str, trials: int, seed: int, out, *, mode: str = "fast", perception: str = "estimators",
             set_name: str | None = None, noise_scale: float = 1.0, handeye_deg: float = 0.0,
             model: str | None = None, position_method: str | None = None, plots: bool = True,
             sweeps: tuple[str, ...] = (), sweep_trials: int | None = None, workers: int = 1,
             progress: bool = False, scenario_kw: dict | None = None, engine: str = "local",
             address: str | None = None) -> dict:
    """Run the evaluation and write its files to ``out``; returns the metrics dict (also metrics.json)."""
    return run_control(controller, trials, seed, out, mode=mode, perception=perception, set_name=set_name,
                       noise_scale=noise_scale, handeye_deg=handeye_deg, model=model,
                       position_method=position_method, plots=plots, sweeps=sweeps, sweep_trials=sweep_trials,
                       workers=workers, progress=progress, scenario_kw=scenario_kw, engine=engine,
                       address=address).metrics


def run_control(controller: str, trials: int, seed: int, out, *, mode: str = "fast", perception: str = "estimators",
                set_name: str | None = None, noise_scale: float = 1.0, handeye_deg: float = 0.0,
                model: str | None = None, position_method: str | None = None, plots: bool = True,
                sweeps: tuple[str, ...] = (), sweep_trials: int | None = None, workers: int = 1,
                progress: bool = False, scenario_kw: dict | None = None, engine: str = "local",
                address: str | None = None) -> "ControlResult":
    """:func:`evaluate` returning the :class:`ControlResult` (its files written to ``out``)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; known: {CONTROLLERS}")
    if mode not in MODES or perception not in PERCEPTIONS:
        raise ValueError(f"mode must be one of {MODES} and perception one of {PERCEPTIONS}")
    if int(trials) < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    set_name = set_name or default_set(controller)
    if set_name != default_set(controller):
        raise ValueError(f"controller {controller!r} runs on the {default_set(controller)!r} set, not {set_name!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = TrialConfig(controller, mode=mode, perception=perception, noise_scale=noise_scale,
                      position_method=position_method, model=model, handeye_deg=handeye_deg,
                      scenario_kw=dict(scenario_kw or {}))
    from ..engine.ray_engine import session

    with session(engine, address, workers):  # one Ray connection for the trials and every sweep
        return _evaluate(cfg, controller, trials, seed, out, set_name, mode, perception, noise_scale, handeye_deg,
                         scenario_kw, plots, sweeps, sweep_trials, workers, progress, engine, address)


def _evaluate(cfg, controller, trials, seed, out, set_name, mode, perception, noise_scale, handeye_deg, scenario_kw,
              plots, sweeps, sweep_trials, workers, progress, engine, address) -> "ControlResult":
    t0 = time.perf_counter()
    rows = run_trials(cfg, set_name, trials, seed, workers=workers, progress=progress, engine=engine, address=address)
    wall = time.perf_counter() - t0
    metrics = {"controller": controller, "set": set_name, "mode": mode, "perception": perception,
               "seed": seed, "noise_scale": noise_scale, "handeye_error_deg": handeye_deg,
               "scenario_kw": dict(scenario_kw or {}), **summarise(rows),
               "wall_s": round(wall, 2), "episodes_per_min": round(60 * trials / max(wall, 1e-9), 1)}
    metrics["by_variant"] = {v: summarise([r for r in rows if r["variant"] == v])
                             for v in sorted({r["variant"] for r in rows})}
    metrics["paper"] = paper_beside(controller, set_name, metrics)
    metrics["environment"] = environment_record()
    if plots:
        metrics["plots"] = [str(Path(q).relative_to(out)) for q in example_plots(cfg, set_name, seed, out / "plots")]
    for name in sweeps:
        n_sw = int(sweep_trials or min(trials, 60))
        metrics[f"sweep_{name}"] = sweep(cfg, set_name, name, n_sw, seed, out, workers=workers, engine=engine,
                                         address=address)
    res = ControlResult(metrics, rows)
    res.timing = {"wall_s": round(wall, 3), "engine": engine, "workers": workers}
    res.save(out, plots=False)  # per_trial.csv, metrics.json, report.txt, timing.json
    return res


def paper_beside(controller: str, set_name: str, m: dict) -> dict:
    """The paper's figures for this controller and set next to ours; only the controller the paper reports
    (fuzzy HVSC on the growth-angle set) gets them, the others the source and why there is none."""
    if set_name == "growth-angle":
        p = PAPER["growth-angle"]
        if controller != PAPER_CONTROLLER:
            return {"source": p["source"], "controller": PAPER_CONTROLLER,
                    "note": f"the paper reports figures for fuzzy HVSC ({PAPER_CONTROLLER}) only, none for {controller}"}
        side = {v: {"paper": p["success_rate"].get(v), "ours": m["by_variant"][v]["success_rate"]}
                for v in m["by_variant"]}
        return {"source": p["source"], "compares": "fuzzy HVSC (the paper's controller)", "controller": controller,
                "by_growth_angle": side, "overall": {"paper": p["overall_success_rate"], "ours": m["success_rate"]},
                "mean_time_s": {"paper": p["mean_time_s"], "ours": m["mean_time_s"]}, "note": p["note"]}
    p = PAPER["grasp"]
    hits = p["hits"].get(controller, {})
    side = {v: {"paper_hits": hits.get(v), "paper_rate": round(hits[v][0] / hits[v][1], 4) if v in hits else None,
                "ours": m["by_variant"][v]["success_rate"], "ours_n": m["by_variant"][v]["n"]}
            for v in m["by_variant"]}
    return {"source": p["source"], "by_placement": side}


def example_plots(cfg: TrialConfig, set_name: str, seed: int, plot_dir: Path) -> list[str]:
    """Re-run trial 0 with the true errors recorded and save its error, camera-path and joint plots."""
    ex = TrialConfig(**{**cfg.__dict__, "record_truth": True, "arms": cfg.arms})
    variant, k = scenario_set(set_name, 1, seed)[0]
    sc, ep, outc = run_trial(ex, set_name, variant, seed, k)
    title = f"{cfg.controller} ({sc.name}, {'success' if outc.success else outc.failure})"
    paths = [ep.plot_error(plot_dir / "errors.png", title), ep.plot_camera_path(plot_dir / "camera_path.png", title),
             ep.plot_joints(plot_dir / "joints.png", title), ep.plot_twist(plot_dir / "twist.png", title)]
    return [str(p) for p in paths]


def sweep(cfg: TrialConfig, set_name: str, name: str, trials: int, seed: int, out: Path, *,
          workers: int = 1, engine: str = "local", address: str | None = None) -> list[dict]:
    """Success rate against depth-noise scale (``noise``), start distance (``distance``) or the hand-eye
    calibration error (``handeye``: the believed camera pose rotated about a random axis across the optical
    axis, which moves every estimate across the line of sight by about distance x angle)."""
    from .plots import plot_sweep

    rows = []
    if name == "noise":
        for s in NOISE_SCALES:
            c = TrialConfig(**{**cfg.__dict__, "noise_scale": s, "arms": cfg.arms})
            r = summarise(run_trials(c, set_name, trials, seed, workers=workers, engine=engine, address=address))
            rows.append({"noise_scale": s, **{k: r[k] for k in ("n", "success_rate", "ci95", "mean_time_s")}})
        x_key, xlabel = "noise_scale", "depth-noise scale (x the camera's RMS)"
    elif name == "distance":
        key = "depth_range" if set_name == "growth-angle" else "distance_range"
        for lo, hi in DISTANCE_BINS[set_name]:
            c = TrialConfig(**{**cfg.__dict__, "scenario_kw": {**cfg.scenario_kw, key: (lo, hi)}, "arms": cfg.arms})
            r = summarise(run_trials(c, set_name, trials, seed, workers=workers, engine=engine, address=address))
            rows.append({"distance_m": round(0.5 * (lo + hi), 3), "range_m": [lo, hi],
                         **{k: r[k] for k in ("n", "success_rate", "ci95", "mean_time_s")}})
        x_key, xlabel = "distance_m", "start distance (m)" if set_name == "grasp" else "start depth (m)"
    elif name == "handeye":
        for d in HANDEYE_DEG:
            c = TrialConfig(**{**cfg.__dict__, "handeye_deg": d, "arms": cfg.arms})
            r = summarise(run_trials(c, set_name, trials, seed, workers=workers, engine=engine, address=address))
            rows.append({"handeye_deg": d, **{k: r[k] for k in ("n", "success_rate", "ci95", "mean_time_s")}})
        x_key, xlabel = "handeye_deg", "hand-eye rotation error (deg)"
    else:
        raise ValueError(f"unknown sweep {name!r}; known: {SWEEPS}")
    with open(out / f"sweep_{name}.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([x_key, "n", "success_rate", "ci95_low", "ci95_high", "mean_time_s"])
        for r in rows:
            w.writerow([r[x_key], r["n"], r["success_rate"], r["ci95"][0], r["ci95"][1], r["mean_time_s"]])
    plot_sweep(rows, x_key, out / "plots" / f"sweep_{name}.png", f"{cfg.controller}: success vs {name}", xlabel)
    return rows


__all__ = ["PAPER", "ControlResult", "TrialEvaluator", "evaluate", "run_control", "run_trials", "summarise", "sweep",
           "wilson"]
