"""``make bench``: throughput of each stage, written as a table and a JSON file (no timing assertions in tests).

Run: ``python -m tomatovision.bench [--out DIR] [--only STAGE ...]`` (default --out reports/bench).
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
import numpy as np

from . import __version__


def raycast_floor(frames: int = 40, seed: int = 1) -> dict:
    """The generator's floor: open3d's RaycastingScene alone (build the scene's triangles, cast one ray per
    pixel at 640 x 480) on the generator's own scenes; meshes are built before the clock starts."""
    import numpy as np
    import open3d as o3d

    from .camera import CameraIntrinsics
    from .synth import meshes
    from .synth.render import _rays
    from .synth.styles import sample_scene

    rng = np.random.default_rng(seed)
    tris = []
    for _ in range(frames):
        sc = sample_scene(rng)
        parts = [meshes.ellipsoid(f.center, f.rotation, f.semi_axes, 24) for f in sc.fruits]
        parts += [meshes.tube(t.points, t.radius, 12 if t.kind == "main_stem" else 8) for t in sc.tubes]
        parts += [(p.verts, p.faces) for p in sc.parts]
        tris.append([(o3d.core.Tensor(np.ascontiguousarray(v, np.float32)),
                      o3d.core.Tensor(np.ascontiguousarray(f, np.uint32))) for v, f in parts])
    _, rays = _rays(CameraIntrinsics.from_model("d405"))  # the generator's default camera
    t = time.perf_counter()
    for parts in tris:
        rc = o3d.t.geometry.RaycastingScene()
        for v, f in parts:
            rc.add_triangles(v, f)
        rc.cast_rays(rays)["t_hit"].numpy()
    dt = time.perf_counter() - t
    return {"frames": frames, "seconds": dt, "frames_per_s": frames / dt}


def bench_synth(frames: int = 40) -> list[dict]:
    """Generator throughput (640 x 480, files written, one process) against its floors: open3d's ray casting
    alone, and ray casting plus encoding the frame's two PNGs (what writing the files costs at least)."""
    from .synth.generator import generate

    floor = raycast_floor(frames)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        generate(Path(tmp) / "ds", frames, seed=1, workers=1, progress=False)
        dt = time.perf_counter() - t
        images = sorted((Path(tmp) / "ds").rglob("*.png"))
        decoded = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in images]
        t = time.perf_counter()
        for im in decoded:
            cv2.imencode(".png", im)
        png_s = time.perf_counter() - t
    fps = frames / dt
    both = frames / (floor["seconds"] + png_s)
    return [{"stage": "synth.raycast-floor", **floor},
            {"stage": "synth.raycast+png-floor", "frames": frames, "frames_per_s": both, "png_encode_s": png_s},
            {"stage": "synth (1 process)", "frames": frames, "seconds": dt, "frames_per_s": fps,
             "x_raycast_floor": floor["frames_per_s"] / fps, "x_raycast_png_floor": both / fps,
             "target_x_floor": 2.0}]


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


def _pycocotools_plain(gt: dict, results: list[dict], iou_type: str, cat_ids: list[int]) -> list[float]:
    """The reference a user would run: pycocotools' COCO on the dict, loadRes, COCOeval on ``cat_ids``; the
    records keep only the field scored (with a bbox present, loadRes would take a mask's area from its box)."""
    import contextlib
    import copy
    import io

    from .metrics.coco import _for_iou_type

    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):
        g = COCO()
        g.dataset = gt
        g.createIndex()
        d = g.loadRes(copy.deepcopy(_for_iou_type(results, iou_type)))  # loadRes writes into the records
        e = COCOeval(g, d, iou_type)
        e.params.catIds = cat_ids
        e.evaluate()
        e.accumulate()
        e.summarize()
    return [float(x) for x in e.stats]


def bench_coco(card: str = "tomato-synth-v1") -> list[dict]:
    """Our COCO scoring (tomatovision.metrics.coco, faster-coco-eval, one thread) against plain pycocotools on
    the same predictions (cr-threshold on every image of the benchmark, its class fruit): best of five each,
    and whether the 12 COCO numbers are identical."""
    from .data import load
    from .data.cards import resolve
    from .metrics.coco import STATS, coco_evaluate, results_from_instances
    from .models import get

    ds = load(resolve(card))
    model = get("cr-threshold")
    cat_ids = {name: cid for cid, name in ds.cat_names.items()}
    ids = [cat_ids[c] for c in model.classes]
    results = []
    for s in ds:
        results += results_from_instances(s.image_id, model.predict(s.frame), cat_ids)
    gt = ds.coco_dict()
    rows = []
    for iou in ("bbox", "segm"):
        ours, ref, a, b = 1e9, 1e9, None, None
        for _ in range(5):
            t = time.perf_counter()
            a = coco_evaluate(gt, results, iou, cat_ids=ids)
            ours = min(ours, time.perf_counter() - t)
            t = time.perf_counter()
            b = _pycocotools_plain(gt, results, iou, ids)
            ref = min(ref, time.perf_counter() - t)
        same = all(abs((a[k] if a[k] is not None else -1.0) - round(v, 6)) < 1e-6 for k, v in zip(STATS, b))
        rows.append({"stage": f"coco-eval.{iou}", "images": len(ds), "detections": len(results),
                     "ours_s": ours, "pycocotools_s": ref, "speedup": ref / ours, "target_speedup": 3.0,
                     "identical": same})
    return rows


def photo_sized(frame, size=(1024, 768)):
    """``frame`` resized to a phone photo's 1024 x 768, without depth (as a real photo comes)."""
    import dataclasses

    from .frame import RGBDFrame

    w, h = size
    s = w / frame.intrinsics.width
    i = frame.intrinsics
    intr = dataclasses.replace(i, fx=i.fx * s, fy=i.fy * s, cx=i.cx * s, cy=i.cy * s, width=w, height=h)
    return RGBDFrame(cv2.resize(frame.rgb, size, interpolation=cv2.INTER_LINEAR), np.zeros((h, w), np.float32), intr, 0)


def bench_models(card: str = "tomato-synth-ci") -> list[dict]:
    """Median CPU latency per image of each ready model, on the card's 640 x 480 RGB-D frames and on the same
    frames at a phone photo's 1024 x 768 without depth (issue 13: real photos), with torch's thread count."""
    import torch

    from .data import load
    from .data.cards import resolve
    from .models import available, get, info

    ds = load(resolve(card)).split("test")
    frames = [ds[i].frame for i in range(min(20, len(ds)))]
    photos = [photo_sized(f) for f in frames[:8]]
    rows = []
    for name in available():
        if info(name)["status"] != "ready":
            rows.append({"stage": f"model.{name}", "skipped": info(name)["status"][:60]})
            continue
        m = get(name)
        for tag, fs in (("", frames), ("@1024x768-rgb", photos)):
            m.predict(fs[0])
            times = []
            for f in fs:
                t = time.perf_counter()
                m.predict(f)
                times.append(time.perf_counter() - t)
            ms = 1000 * statistics.median(times)
            rows.append({"stage": f"model.{name}{tag}", "frames": len(fs), "ms_per_frame": ms,
                         "frames_per_s": 1000 / ms, "threads": torch.get_num_threads()})
    return rows


def bench_control() -> list[dict]:
    """Fast-mode episodes per minute: one process (and per CPU second), and the machine's two cores (the
    engine's local processes, as ``evaluate all`` runs them); render-mode trials per minute with a shipped
    model in the loop (``control.bench.run_render``: frames, model runs and seconds per trial), in one process
    and on the cores."""
    from .control.bench import RENDER_MODEL, TARGET_RENDER_TRIALS_PER_MIN, run, run_render
    from .control.episode_factory import TrialConfig
    from .control.evaluate import run_trials
    from .engine.options import EngineOptions

    r = run()
    rows = [{"stage": "control.fast (1 process)", "episodes_per_min": r["episodes_per_min"],
             "episodes_per_cpu_min": r["episodes_per_cpu_min"], "target": r["target_episodes_per_min"]}]
    workers = min(2, __import__("os").cpu_count() or 1)
    n = 400
    t = time.perf_counter()
    run_trials(TrialConfig("hvsc-fuzzy"), "growth-angle", n, 12345, options=EngineOptions(workers=workers))
    dt = time.perf_counter() - t
    rows.append({"stage": f"control.fast ({workers} workers)", "episodes_per_min": 60 * n / dt,
                 "target": r["target_episodes_per_min"], "meets_target": 60 * n / dt >= r["target_episodes_per_min"]})
    # render mode with a shipped model in the loop: one process (where a trial's time goes), then the cores
    rr = run_render()
    rows.append({"stage": f"{rr['name']} (1 process)",
                 **{k: v for k, v in rr.items() if k not in ("name", "meets_target")},
                 "meets_target": rr["meets_target"]})
    n_r = 6 * workers
    t = time.perf_counter()
    res = run_trials(TrialConfig(rr["controller"], mode="render", model=RENDER_MODEL), "growth-angle", n_r, 0,
                     options=EngineOptions(workers=workers))
    dt = time.perf_counter() - t
    rows.append({"stage": f"{rr['name']} ({workers} workers)", "trials": n_r, "trials_per_min": 60 * n_r / dt,
                 "success_rate": sum(x["success"] for x in res) / n_r, "target": TARGET_RENDER_TRIALS_PER_MIN,
                 "meets_target": 60 * n_r / dt >= TARGET_RENDER_TRIALS_PER_MIN})
    return rows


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


def bench_scale(card: str = "tomato-synth-v1", trials: int = 1200) -> list[dict]:
    """The scaling curve of docs/scale.md: the estimators (ground-truth masks, every frame of the card) and
    fast-mode control trials with 1 and 2 local processes and on a local Ray with 2 CPUs (started before the
    clock: its start-up is reported apart)."""
    from .control.episode_factory import TrialConfig
    from .control.evaluate import run_trials
    from .engine.options import EngineOptions
    from .evaluation import ApproachEvaluator, PoseEvaluator, PositionEvaluator, run

    def evs():
        return [ApproachEvaluator(n_resamples=100), PoseEvaluator(("conjugate",), n_resamples=100),
                PositionEvaluator(("bbox-mean", "cap-mean"), ("mask",), n_resamples=100)]

    rows = []
    cfg = TrialConfig("hvsc-fuzzy")
    run_trials(cfg, "growth-angle", 3, 1)  # warm-up
    setups = [("local", 1), ("local", 2), ("ray", 2)]
    from .engine.ray_engine import session

    for engine, workers in setups:
        t = time.perf_counter()
        with session(engine, None, workers):  # a local Ray for engine "ray"; its start-up timed apart
            started = time.perf_counter() - t
            t = time.perf_counter()
            (r, *_) = run(evs(), card, split=None, options=EngineOptions(engine, workers))
            dt = time.perf_counter() - t
            t = time.perf_counter()
            run_trials(cfg, "growth-angle", trials, 7, options=EngineOptions(engine, workers))
            dc = time.perf_counter() - t
        n = r.timing["frames"]
        rows.append({"stage": f"scale.{engine} x{workers}", "frames": n, "frames_per_s": n / dt,
                     "trials_per_min": 60 * trials / dc, "engine_start_s": started})
    return rows


STAGES = {"synth": bench_synth, "decode": bench_decode, "estimators": bench_estimators, "coco": bench_coco,
          "models": bench_models, "control": bench_control, "evaluate-all": bench_evaluate_all,
          "scale": bench_scale}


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
    ap = argparse.ArgumentParser(prog="python -m tomatovision.bench",
                                 description="Throughput of each stage (make bench), written as bench.txt and bench.json.")
    ap.add_argument("--out", default="reports/bench", help="Output folder (default: %(default)s).")
    ap.add_argument("--only", nargs="*", choices=sorted(STAGES), metavar="STAGE",
                    help=f"Only these stages ({', '.join(sorted(STAGES))}; default: all).")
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
