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


from ..engine import Job, execute
from ..evaluation.control import ATTRIBUTION_KEYS, ControlResult, TrialEvaluator, attribute, summarise
from ..engine.options import LOCAL, EngineOptions
from ..environment import environment_record
from .episode_factory import TrialConfig, default_set, run_trial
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


def _r(x, nd=4):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else round(float(x), nd)


def trial_row(k: int, variant: str, sc, out) -> dict:
    """One per_trial.csv row."""
    f, m, s = out.final, sc.meta, out.switch_times
    pos = f.get("pos_err_m")
    row = {"trial": k, "variant": variant, "success": int(out.success), "failure": out.failure,
            "detail": out.detail, "time_s": _r(out.time_s, 3), "harvest_time_s": _r(out.harvest_time_s, 3),
            "steps": out.steps, "switch_ibvs_s": _r(s.get("ibvs"), 3), "switch_cut_s": _r(s.get("cut"), 3),
            "acquired_s": _r(s.get("move-view", s.get("move-pregrasp")), 3),
            "switch_observe1_s": _r(s.get("observe1"), 3), "switch_grasp_s": _r(s.get("grasp"), 3), "pos_err_mm": _r(None if pos is None else 1000 * pos, 2),
            "phi_err_deg": _r(f.get("phi_err_deg"), 2), "theta_err_deg": _r(f.get("theta_err_deg"), 2),
            "est_err_mm": _r(None if f.get("est_err_m") is None else 1000 * f["est_err_m"], 2),
            "growth_angle_deg": m.get("growth_angle_deg"), "phi0_deg": _r(m.get("phi0_deg"), 2),
            "theta0_deg": _r(m.get("theta0_deg"), 2), "start_depth_m": _r(m.get("start_depth_m"), 3),
            "placement": m.get("placement"), "distance_m": _r(m.get("distance_m"), 3),
            "in_view": f.get("in_view"), "blocked_by": f.get("blocked_by", ""), "limit_steps": f.get("limit_steps", 0),
            **{key: _r(f.get(key), 2) for key in ATTRIBUTION_KEYS}}
    row["cause"] = attribute(row)
    return row


def _one(cfg: TrialConfig, set_name: str, seed: int, variant: str, k: int) -> dict:
    sc, ep, out = run_trial(cfg, set_name, variant, seed, k)
    return trial_row(k, variant, sc, out)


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


def trials_result(cfg: TrialConfig, set_name: str, trials: int, seed: int, *, options: EngineOptions = LOCAL,
                  progress: bool = False) -> "ControlResult":
    """``trials`` trials summarised (``TrialEvaluator.result()``; deterministic for a seed, whatever
    ``options``: serial, local processes or Ray)."""
    jobs = [(set_name, seed, v, k) for v, k in scenario_set(set_name, trials, seed)]
    serial = options.engine == "local" and (options.workers <= 1 or len(jobs) <= 1)
    job = TrialJob(cfg if serial else replace(cfg, arms={}),  # the arm cache does not pickle
                   jobs, [TrialEvaluator()], {"trials_s": 0.0}, progress)
    (ev,), _, _ = execute(job, workers=options.workers, engine=options.engine, address=options.address)
    return ev.result()


def run_trials(cfg: TrialConfig, set_name: str, trials: int, seed: int, *, options: EngineOptions = LOCAL,
               progress: bool = False) -> list[dict]:
    """The per-trial rows of :func:`trials_result`."""
    return trials_result(cfg, set_name, trials, seed, options=options, progress=progress).rows


def run_control(cfg: TrialConfig, trials: int, seed: int, out, *, set_name: str | None = None, plots: bool = True,
                sweeps: tuple[str, ...] = (), sweep_trials: int | None = None, options: EngineOptions = LOCAL,
                progress: bool = False) -> "ControlResult":
    """``trials`` trials of ``cfg`` (controller, mode, perception, noise, model ...) on its scenario set, with the
    paper's figures beside ours, example plots and the sweeps; writes its files to ``out``."""
    if cfg.mode not in MODES or cfg.perception not in PERCEPTIONS:
        raise ValueError(f"mode must be one of {MODES} and perception one of {PERCEPTIONS}")
    if int(trials) < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    set_name = set_name or default_set(cfg.controller)
    if set_name != default_set(cfg.controller):
        raise ValueError(f"controller {cfg.controller!r} runs on the {default_set(cfg.controller)!r} set, not "
                         f"{set_name!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from ..engine.ray_engine import session

    with session(options.engine, options.address, options.workers):  # one Ray connection for trials and sweeps
        t0 = time.perf_counter()
        res = trials_result(cfg, set_name, trials, seed, options=options, progress=progress)
        wall = time.perf_counter() - t0
        rows = res.rows
        metrics = {"controller": cfg.controller, "set": set_name, "mode": cfg.mode, "perception": cfg.perception,
                   "model": cfg.model, "conditions": cfg.conditions, "seed": seed, "noise_scale": cfg.noise_scale, "handeye_error_deg": cfg.handeye_deg,
                   "scenario_kw": dict(cfg.scenario_kw or {}), **res.metrics,
                   "wall_s": round(wall, 2), "episodes_per_min": round(60 * trials / max(wall, 1e-9), 1)}
        metrics["by_variant"] = {v: summarise([r for r in rows if r["variant"] == v])
                                 for v in sorted({r["variant"] for r in rows})}
        metrics["paper"] = paper_beside(cfg.controller, set_name, metrics)
        metrics["environment"] = environment_record()
        if plots:
            metrics["plots"] = [str(Path(q).relative_to(out)) for q in example_plots(cfg, set_name, seed,
                                                                                       out / "plots")]
        for name in sweeps:
            metrics[f"sweep_{name}"] = sweep(cfg, set_name, name, int(sweep_trials or min(trials, 60)), seed, out,
                                             options=options)
    res = ControlResult(metrics, rows)
    res.timing = {"wall_s": round(wall, 3), "engine": options.engine, "workers": options.workers}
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
          options: EngineOptions = LOCAL) -> list[dict]:
    """Success rate against depth-noise scale (``noise``), start distance (``distance``) or the hand-eye
    calibration error (``handeye``: the believed camera pose rotated about a random axis across the optical
    axis, which moves every estimate across the line of sight by about distance x angle)."""
    from .plots import plot_sweep

    rows = []
    if name == "noise":
        for s in NOISE_SCALES:
            c = TrialConfig(**{**cfg.__dict__, "noise_scale": s, "arms": cfg.arms})
            r = trials_result(c, set_name, trials, seed, options=options).metrics
            rows.append({"noise_scale": s, **{k: r[k] for k in ("n", "success_rate", "ci95", "mean_time_s")}})
        x_key, xlabel = "noise_scale", "depth-noise scale (x the camera's RMS)"
    elif name == "distance":
        key = "depth_range" if set_name == "growth-angle" else "distance_range"
        for lo, hi in DISTANCE_BINS[set_name]:
            c = TrialConfig(**{**cfg.__dict__, "scenario_kw": {**cfg.scenario_kw, key: (lo, hi)}, "arms": cfg.arms})
            r = trials_result(c, set_name, trials, seed, options=options).metrics
            rows.append({"distance_m": round(0.5 * (lo + hi), 3), "range_m": [lo, hi],
                         **{k: r[k] for k in ("n", "success_rate", "ci95", "mean_time_s")}})
        x_key, xlabel = "distance_m", "start distance (m)" if set_name == "grasp" else "start depth (m)"
    elif name == "handeye":
        for d in HANDEYE_DEG:
            c = TrialConfig(**{**cfg.__dict__, "handeye_deg": d, "arms": cfg.arms})
            r = trials_result(c, set_name, trials, seed, options=options).metrics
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


__all__ = ["PAPER", "paper_beside", "run_control", "run_trials", "sweep", "trials_result"]
