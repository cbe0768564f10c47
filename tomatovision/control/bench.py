"""Benchmark of the fast mode: harvesting episodes (fuzzy HVSC, growth-angle set, estimators' fast model)
and grasp episodes (B2VA) per minute, after a warm-up (imports, arm models); and of the render mode with a
shipped model in the loop (:func:`run_render`: trials per minute and where a trial's time goes). Called by
``make bench`` (``python -m tomatovision.bench --only control``).

The machine is shared, so both the wall-clock rate and the rate per CPU second of this process are reported;
the targets are 1000 fast episodes and 6 render trials with a model per minute.
"""
from __future__ import annotations

import time

TARGET_EPISODES_PER_MIN = 1000.0
TARGET_RENDER_TRIALS_PER_MIN = 6.0
RENDER_MODEL = "two-stage"  # the default fruit detector (faster-rcnn) with masks from stem-seg's fruit pixels


def _rate(cfg, set_name: str, n: int, seed: int) -> dict:
    from .evaluate import run_trials

    w0, c0 = time.perf_counter(), time.process_time()
    rows = run_trials(cfg, set_name, n, seed)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return {"episodes": n, "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
            "episodes_per_min": round(60.0 * n / max(wall, 1e-9), 1),
            "episodes_per_cpu_min": round(60.0 * n / max(cpu, 1e-9), 1),
            "success_rate": round(sum(r["success"] for r in rows) / n, 4),
            "mean_steps": round(sum(r["steps"] for r in rows) / n, 1)}


def run(n: int = 200, seed: int = 12345) -> dict:
    """Measure the fast mode; returns a dict with ``episodes_per_min`` (harvest) and a pass flag."""
    from .episode_factory import TrialConfig

    harvest = TrialConfig("hvsc-fuzzy")
    grasp = TrialConfig("b2va")
    _rate(harvest, "growth-angle", 3, seed + 1)  # warm-up: imports, rtb models, caches
    _rate(grasp, "grasp", 2, seed + 1)
    h = _rate(harvest, "growth-angle", n, seed)
    g = _rate(grasp, "grasp", max(n // 4, 1), seed)
    return {"name": "control.fast", "harvest_hvsc_fuzzy": h, "grasp_b2va": g,
            "episodes_per_min": h["episodes_per_min"], "episodes_per_cpu_min": h["episodes_per_cpu_min"],
            "target_episodes_per_min": TARGET_EPISODES_PER_MIN,
            "meets_target": bool(h["episodes_per_cpu_min"] >= TARGET_EPISODES_PER_MIN)}


def run_render(n: int = 6, seed: int = 0, model: str = RENDER_MODEL, controller: str = "hvsc-fuzzy") -> dict:
    """Render-mode trials with ``model`` in the loop, in this process (the model loaded before the clock, as a
    run loads it once): trials per minute (wall and CPU), success, and per trial the frames rendered, their
    pixels, the model's runs and the seconds spent rendering, in the model and in the estimators."""
    from .episode_factory import TrialConfig, default_set, make_episode
    from .scenarios import build, scenario_set
    from .tracking import cached_model

    cfg = TrialConfig(controller, mode="render", model=model)
    set_name = default_set(controller)
    cached_model(model)
    tot = {"frames": 0, "pixels": 0, "model_runs": 0, "full_frames": 0, "render_s": 0.0, "model_s": 0.0,
           "estimate_s": 0.0}
    ok = steps = 0
    w0, c0 = time.perf_counter(), time.process_time()
    for variant, k in scenario_set(set_name, n, seed):
        ep = make_episode(cfg, build(set_name, variant, seed, k), seed * 100003 + k)
        out = ep.run()
        ok += out.success
        steps += out.steps
        for key in tot:
            tot[key] += ep.camera.stats[key]
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    per = {f"{k}_per_trial": round(v / n, 3) for k, v in tot.items()}
    per["px_per_frame"] = round(tot["pixels"] / max(tot["frames"], 1))
    per["ms_per_model_run"] = round(1000 * tot["model_s"] / max(tot["model_runs"], 1), 1)
    return {"name": f"control.render+{model}", "controller": controller, "trials": n, "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2), "trials_per_min": round(60.0 * n / max(wall, 1e-9), 2),
            "trials_per_cpu_min": round(60.0 * n / max(cpu, 1e-9), 2), "success_rate": round(ok / n, 4),
            "mean_steps": round(steps / n, 1), "detect_every": cfg.detect_every, **per,
            "other_s_per_trial": round((wall - tot["render_s"] - tot["model_s"] - tot["estimate_s"]) / n, 3),
            "target_trials_per_min": TARGET_RENDER_TRIALS_PER_MIN,
            "meets_target": bool(60.0 * n / max(wall, 1e-9) >= TARGET_RENDER_TRIALS_PER_MIN)}


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(), indent=2))
    print(json.dumps(run_render(), indent=2))
