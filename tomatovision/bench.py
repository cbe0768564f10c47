"""``make bench``: throughput of each stage, written as a table and a JSON file (no timing assertions in tests).

Run: ``python -m tomatovision.bench [--out reports/bench] [--frames N]``.
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import cv2

from . import __version__


def bench_synth(frames: int = 120) -> dict:
    """Generator throughput: frames/s at 640x480 with files written (default worker count)."""
    from .synth.generator import generate

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        generate(Path(tmp) / "ds", frames, seed=1, progress=False)
        dt = time.perf_counter() - t
    return {"stage": "synth", "frames": frames, "seconds": dt, "frames_per_s": frames / dt}


def decode_floor_ms(ds, n: int = 60) -> float:
    """Median time to decode one frame's two PNGs (RGB + depth): the floor of an offline evaluator."""
    times = []
    for rec in ds.images[:n]:
        t = time.perf_counter()
        cv2.imread(str(ds.image_root / rec["file_name"]), cv2.IMREAD_COLOR)
        cv2.imread(str(ds.image_root / rec["depth_file"]), cv2.IMREAD_UNCHANGED)
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def bench_decode(card: str = "tomato-synth-v1") -> dict:
    from .data import load
    from .data.cards import resolve

    t = time.perf_counter()
    ds = load(resolve(card))
    load_s = time.perf_counter() - t
    ms = decode_floor_ms(ds.split("test"))
    return {"stage": "decode-floor", "frames": min(60, len(ds.split("test"))), "ms_per_frame": ms,
            "frames_per_s": 1000 / ms, "load_validate_s": load_s}


def bench_estimators(card: str = "tomato-synth-v1") -> list[dict]:
    """Per-frame cost of each estimator stage (ground-truth masks, test split) against the PNG-decoding floor."""
    from .evaluation import ApproachEvaluator, PoseEvaluator, PositionEvaluator, run
    from .pipeline import load_config

    est = load_config().estimators
    evs = [ApproachEvaluator(tuple(est.approach.methods), n_resamples=100),
           PoseEvaluator(tuple(est.pose.theta_modes), n_resamples=100),
           PositionEvaluator(tuple(est.position.methods), tuple(est.position.regions), n_resamples=100)]
    rows = []
    t = time.perf_counter()
    results = run(evs, card, split="test")
    wall = time.perf_counter() - t
    for r in results:
        tm = r.timing
        rows.append({"stage": f"estimators.{r.task}", "frames": tm["frames"],
                     "ms_per_frame": tm["estimators_ms_per_frame"], "frames_per_s": 1000 / tm["estimators_ms_per_frame"],
                     "x_decode_floor": tm["estimator_vs_decode"], "decode_ms": tm["decode_ms_per_frame"]})
    n = results[0].timing["frames"]
    rows.append({"stage": "estimators.all (one pass)", "frames": n, "ms_per_frame": 1000 * wall / n,
                 "frames_per_s": n / wall})
    return rows


def bench_coco(card: str = "tomato-synth-v1") -> list[dict]:
    """faster-coco-eval against pycocotools on the same predictions (cr-threshold masks on every image of the
    benchmark): best of three timings each, and whether the numbers are identical."""
    from .data import load
    from .data.cards import resolve
    from .metrics.coco import coco_evaluate, results_from_instances
    from .models import get

    ds = load(resolve(card))
    model = get("cr-threshold")
    cat_ids = {name: cid for cid, name in ds.cat_names.items()}
    results = []
    for s in ds:
        results += results_from_instances(s.image_id, model.predict(s.frame), cat_ids)
    gt = ds.coco_dict()
    rows = []
    for iou in ("bbox", "segm"):
        out = {}
        for backend in ("faster-coco-eval", "pycocotools"):
            best = None
            for _ in range(3):
                t = time.perf_counter()
                res = coco_evaluate(gt, results, iou, backend=backend)
                best = min(best or 1e9, time.perf_counter() - t)
            out[backend] = (res, best)
        a, b = out["faster-coco-eval"][0], out["pycocotools"][0]
        same = all(a[k] == b[k] or abs((a[k] or 0) - (b[k] or 0)) < 1e-9 for k in ("AP", "AP50", "AP75", "AR100"))
        rows.append({"stage": f"coco-eval.{iou}", "images": len(ds), "detections": len(results),
                     "faster_s": out["faster-coco-eval"][1], "pycocotools_s": out["pycocotools"][1],
                     "speedup": out["pycocotools"][1] / out["faster-coco-eval"][1], "identical": same})
    return rows


def bench_models(card: str = "tomato-synth-ci") -> list[dict]:
    """Median CPU latency per image of each ready model."""
    from .data import load
    from .data.cards import resolve
    from .models import available, get, info

    ds = load(resolve(card)).split("test")
    frames = [ds[i].frame for i in range(min(20, len(ds)))]
    rows = []
    for name in available():
        if info(name)["status"] != "ready":
            rows.append({"stage": f"model.{name}", "skipped": info(name)["status"][:60]})
            continue
        m = get(name)
        m.predict(frames[0])
        times = []
        for f in frames:
            t = time.perf_counter()
            m.predict(f)
            times.append(time.perf_counter() - t)
        ms = 1000 * statistics.median(times)
        rows.append({"stage": f"model.{name}", "frames": len(frames), "ms_per_frame": ms, "frames_per_s": 1000 / ms})
    return rows


def bench_control() -> dict:
    from .control.bench import run

    r = run()
    return {"stage": "control.fast (episodes)", "episodes_per_min": r["episodes_per_min"],
            "episodes_per_cpu_min": r["episodes_per_cpu_min"], "target": r["target_episodes_per_min"]}


def bench_evaluate_all() -> dict:
    """The whole main job on the default benchmark (models, estimators, control), frames per second."""
    from .pipeline import evaluate_all, load_config

    cfg = load_config()
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        _, doc, errors = evaluate_all(cfg, tmp, "bench", progress=False)
        dt = time.perf_counter() - t
    n = doc["estimators"]["gt"]["approach"]["n_frames"]
    return {"stage": "evaluate all", "frames": n, "seconds": dt, "frames_per_s": n / dt, "errors": len(errors)}


STAGES = {"synth": bench_synth, "decode": bench_decode, "estimators": bench_estimators, "coco": bench_coco,
          "models": bench_models, "control": bench_control, "evaluate-all": bench_evaluate_all}


def format_table(rows: list[dict]) -> str:
    lines = [f"{'stage':<28}{'frames/s':>10}{'ms/frame':>10}  notes", "-" * 90]
    for r in rows:
        fps = r.get("frames_per_s")
        ms = r.get("ms_per_frame", 1000 / fps if fps else None)
        notes = ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()
                          if k not in ("stage", "frames_per_s", "ms_per_frame"))
        fps_s = "" if fps is None else f"{fps:.1f}"
        ms_s = "" if ms is None else f"{ms:.1f}"
        lines.append(f"{r['stage']:<28}{fps_s:>10}{ms_s:>10}  {notes}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="reports/bench")
    ap.add_argument("--only", nargs="*", choices=sorted(STAGES))
    args = ap.parse_args(argv)
    rows = []
    for name, fn in STAGES.items():
        if args.only and name not in args.only:
            continue
        res = fn()
        res = res if isinstance(res, list) else [res]
        rows.extend(res)
        print("\n".join(format_table(res).splitlines()[2:]), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"version": __version__, "machine": {"cpu_count": __import__("os").cpu_count(),
                                                "platform": platform.platform()}, "rows": rows}
    (out / "bench.json").write_text(json.dumps(doc, indent=1))
    table = format_table(rows)
    (out / "bench.txt").write_text(table + "\n")
    print("\n" + table)
    print(f"\nwrote {out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
