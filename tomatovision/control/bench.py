"""Benchmark of the fast mode: harvesting episodes (fuzzy HVSC, growth-angle set, estimators' fast model)
and grasp episodes (B2VA) per minute, after a warm-up (imports, arm models). Called by the lead's ``make bench``.

The machine is shared, so both the wall-clock rate and the rate per CPU second of this process are reported;
the target is 1000 episodes per minute.
"""
from __future__ import annotations

import time

TARGET_EPISODES_PER_MIN = 1000.0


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


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(), indent=2))
