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


STAGES = {"synth": bench_synth, "decode": bench_decode}


def format_table(rows: list[dict]) -> str:
    lines = [f"{'stage':<28}{'frames/s':>10}{'ms/frame':>10}  notes", "-" * 70]
    for r in rows:
        fps = r.get("frames_per_s")
        ms = r.get("ms_per_frame", 1000 / fps if fps else None)
        notes = ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()
                          if k not in ("stage", "frames_per_s", "ms_per_frame"))
        lines.append(f"{r['stage']:<28}{fps if fps is None else f'{fps:10.1f}':>10}"
                     f"{'' if ms is None else f'{ms:10.1f}':>10}  {notes}")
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
        rows.extend(res if isinstance(res, list) else [res])
        print(format_table(rows[-1:]).splitlines()[-1], flush=True)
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
