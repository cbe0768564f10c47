"""Run evaluators over a dataset: each frame is decoded once, its masks matched once, every evaluator fed."""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable

from .. import sweep
from ..data import Dataset, DatasetError, load
from ..data.cards import resolve
from ..data.provenance import provenance
from .approach import ApproachEvaluator
from .base import EvaluationResult, Evaluator
from .matching import gt_masks, matched_masks
from .pose import PoseEvaluator
from .position import PositionEvaluator


@dataclass
class _Job:
    """One run's work, shipped whole to each worker process: the frames, the evaluators and the mask source."""

    ds: Dataset
    records: list[dict]
    evaluators: list[Evaluator]
    model: object | None  # None: the ground-truth masks
    source: str
    score_threshold: float | None  # None with model None
    clock: dict  # seconds per step, added to as frames are processed
    progress: bool


class MasksUnavailable(ValueError):
    """``masks`` names a model that cannot be had (no model zoo yet, unknown name, failed load)."""


def open_dataset(data, split: str | None = "test") -> tuple[Dataset, dict]:
    """A Dataset (or a folder / card name, resolved and loaded) cut to ``split``; and its context for reports."""
    if isinstance(data, Dataset):
        ds, name = data, str(data.root)
    else:
        path = resolve(data).resolve()  # absolute: the loader joins a relative root twice
        ds, name = load(path, check_images=False), str(data)  # bad files still raise DatasetError on read
    sub = ds.split(split)
    info = ds.doc.get("info", {})
    try:
        label_protocol = sweep.protocol_of(info)
    except ValueError as e:
        raise DatasetError(ds.annotations_path, "info.label_protocol", str(e)) from None
    ctx = {"dataset": info.get("card") or name, "dataset_path": str(ds.root), "split": split or "all",
           "camera": info.get("camera"), "noise_scale": float(info.get("noise_scale", 1.0)),
           "dataset_classes": sorted(set(ds.cat_names.values())),
           "label_protocol": label_protocol, "provenance": provenance(ds.root, name)}
    return sub, ctx


def load_model(name: str, weights=None, classes=None):
    """``tomatovision.models.get(name, weights, classes=...)``, imported lazily; MasksUnavailable with the reason
    otherwise. ``weights``: a checkpoint path or manifest name; ``classes``: a yolo-seg / mask-rcnn class map."""
    try:
        from .. import models
    except ImportError as e:
        raise MasksUnavailable(f"--masks {name!r}: the model zoo (tomatovision.models) is not available ({e}); "
                               "use --masks gt") from None
    get = getattr(models, "get", None)
    if get is None:
        raise MasksUnavailable(f"--masks {name!r}: tomatovision.models has no get(name) yet; use --masks gt")
    try:
        return get(name, weights=weights, **({"classes": classes} if classes else {}))
    except Exception as e:  # unknown name, missing weights, optional dependency: all user-facing
        raise MasksUnavailable(f"--masks {name!r}: cannot load the model: {type(e).__name__}: {e}") from None


def predictions_model(path, ds: Dataset, classes=None, score_threshold: float | None = None):
    """A COCO results file (``--masks FILE.json``) as a model over ``ds``; its image ids must be the dataset's."""
    from ..models.predictions import PredictionsFile, parse_classes

    if isinstance(classes, str):
        classes = parse_classes(classes)
    m = PredictionsFile(path, ds.cat_names, classes, score_threshold)
    known = {int(r["id"]) for r in ds.images}
    unknown = sorted(m.image_ids() - known)
    if unknown and not (m.image_ids() & known):
        raise DatasetError(Path(path), "image_id", f"no prediction names an image of this dataset/split "
                           f"(e.g. {unknown[:5]}; the dataset's ids are {min(known)}..{max(known)})")
    m.foreign_images = len(unknown)  # other splits' images: not scored
    return m


def is_predictions_file(masks) -> bool:
    return isinstance(masks, (str, Path)) and str(masks).lower().endswith(".json")


def run(evaluators: Iterable[Evaluator], data, *, split: str | None = "test", masks="gt", limit: int | None = None,
        progress: bool = False, score_threshold: float | None = None, workers: int = 1,
        classes=None, weights=None) -> list[EvaluationResult]:
    """Feed every frame of ``data`` (Dataset, folder or card) to each evaluator; returns their results.

    masks: "gt" (the ground-truth masks), a model name for ``tomatovision.models.get``, a COCO results file
    (``*.json``; ``classes`` maps its categories: tomatovision.models.predictions), a model name with
    ``weights`` (a checkpoint path; ``classes`` maps a yolo-seg / mask-rcnn checkpoint's), or a model object with
    ``predict(frame) -> Instances``; model predictions are matched to the ground truth (:mod:`.matching`) at
    ``score_threshold`` (default: the model's ``score_threshold``, else 0.5). limit: only the first N frames.
    workers: processes; the frames are split in order and the evaluators merged, so results equal a serial run.
    """
    evaluators = list(evaluators)
    ds, ctx = open_dataset(data, split)
    needs_depth = any(isinstance(e, (PoseEvaluator, PositionEvaluator)) for e in evaluators)
    if needs_depth and not ds.has_depth:
        raise DatasetError(ds.annotations_path, "images[].depth_file", "pose and position need depth images; "
                           "some images of this dataset have none")
    if not any("fruit_3d" in a for r in ds.images for a in ds.anns.get(r["id"], [])):
        raise DatasetError(ds.annotations_path, "annotations[].fruit_3d", "no fruit in this split has a 3D label; "
                           "the estimator evaluations score against them (RGB-only datasets: evaluate "
                           "segmentation|detection)")
    model, source = None, "gt"
    if not (isinstance(masks, str) and masks == "gt"):
        if is_predictions_file(masks):
            model = predictions_model(masks, ds, classes, score_threshold)
            source = f"predictions:{Path(masks).name}"
        else:
            model = load_model(masks, weights, classes) if isinstance(masks, str) else masks
            source = masks if isinstance(masks, str) else (getattr(model, "name", "") or type(model).__name__)
        thr = score_threshold if score_threshold is not None else float(getattr(model, "score_threshold", 0.5))
        ctx["score_threshold"] = thr
        describe = getattr(model, "describe", None)
        if callable(describe):
            ctx["model"] = describe()
    for e in evaluators:
        e.reset()
        e.context = dict(ctx)
        if isinstance(e, PositionEvaluator):
            e.camera = e.camera or ctx.get("camera")
            e.noise_scale = ctx.get("noise_scale", e.noise_scale)
    records = ds.images if limit is None else ds.images[: int(limit)]
    clock = {"decode_s": 0.0, "predict_match_s": 0.0, **{f"{e.task}_s": 0.0 for e in evaluators}}
    job = _Job(ds, records, evaluators, model, source, thr if model is not None else None, clock, progress)
    if workers > 1 and len(records) > 1:
        evaluators, clock = _run_parallel(job, workers)
    else:
        _process(job, 0, len(records))
    results = []
    for e in evaluators:
        t0 = time.perf_counter()
        res = e.result()
        res.timing = _timing(clock, e.task, len(records), time.perf_counter() - t0)
        results.append(res)
    return results


def _process(job: _Job, start: int, stop: int) -> None:
    """Feed frames ``start:stop`` to the job's evaluators, adding the time of each step to the job's clock."""
    from tqdm import tqdm

    ds, model, clock = job.ds, job.model, job.clock
    for rec in tqdm(job.records[start:stop], desc="evaluate", unit="frame", disable=not job.progress):
        t0 = time.perf_counter()
        sample = ds.sample(rec)
        t1 = time.perf_counter()
        if model is None:
            fms = gt_masks(sample.instances)
        else:
            fms = matched_masks(sample.instances, model.predict(sample.frame), source=job.source,
                                score_threshold=job.score_threshold)
        t2 = time.perf_counter()
        clock["decode_s"] += t1 - t0
        clock["predict_match_s"] += t2 - t1
        for e in job.evaluators:
            e.process(sample, fms)
            t3 = time.perf_counter()
            clock[f"{e.task}_s"] += t3 - t2
            t2 = t3


_JOB = None  # the job of a worker process (set by _init_worker)


def _init_worker(job: _Job) -> None:
    global _JOB
    _JOB = job


def _chunk(bounds: tuple[int, int]):
    from threadpoolctl import threadpool_limits

    for e in _JOB.evaluators:
        e.reset()
    mine = replace(_JOB, clock={k: 0.0 for k in _JOB.clock}, progress=False)
    with threadpool_limits(1):
        _process(mine, *bounds)
    return mine.evaluators, mine.clock


def _run_parallel(job: _Job, workers: int):
    """Frames split in order into ``workers`` contiguous chunks, one process each; the evaluators' states are
    merged back in frame order, so the result is the serial one (timings add up the processes' work)."""
    from ..parallel import pool

    n = len(job.records)
    edges = [round(i * n / workers) for i in range(workers + 1)]
    with pool(workers, _init_worker, (job,)) as p:
        parts = p.map(_chunk, list(zip(edges[:-1], edges[1:])))
    merged, clock = parts[0]
    for evs, c in parts[1:]:
        for e, other in zip(merged, evs):
            e.merge(other)
        for k, v in c.items():
            clock[k] += v
    for e, orig in zip(merged, job.evaluators):
        e.context = orig.context
    return merged, clock


def _timing(clock: dict, task: str, n_frames: int, summary_s: float) -> dict:
    """Seconds per stage and per frame; ``estimator_vs_decode`` = this task's processing time / PNG decoding."""
    n = max(n_frames, 1)
    out = {"frames": n_frames, **{k: round(v, 4) for k, v in clock.items()}, "summary_s": round(summary_s, 4),
           "decode_ms_per_frame": round(1000 * clock["decode_s"] / n, 3),
           "estimators_ms_per_frame": round(1000 * clock[f"{task}_s"] / n, 3)}
    out["estimator_vs_decode"] = round(clock[f"{task}_s"] / clock["decode_s"], 3) if clock["decode_s"] > 0 else None
    return out


def _one(evaluator: Evaluator, data, split, masks, limit, progress, out) -> EvaluationResult:
    (res,) = run([evaluator], data, split=split, masks=masks, limit=limit, progress=progress)
    if out is not None:
        res.save(Path(out))
    return res


def evaluate_approach(data, *, split: str | None = "test", masks="gt", methods=None,
                      seed: int = 0, n_resamples: int = 2000, limit: int | None = None, progress: bool = False,
                      out=None, **kw):
    """Approach accuracy (:class:`ApproachEvaluator`; methods default: every available one); writes metrics.json,
    per_fruit.csv and plots to ``out``."""
    ev = ApproachEvaluator(methods, seed=seed, n_resamples=n_resamples, **kw)
    return _one(ev, data, split, masks, limit, progress, out)


def evaluate_pose(data, *, split: str | None = "test", masks="gt", theta_modes=("metric", "eq7", "eq2-pixels", "conjugate",
                  "spheroid"), seed: int = 0, n_resamples: int = 2000, limit: int | None = None, progress: bool = False,
                  out=None, **kw):
    """phi / theta errors per theta_mode (:class:`PoseEvaluator`)."""
    ev = PoseEvaluator(theta_modes, seed=seed, n_resamples=n_resamples, **kw)
    return _one(ev, data, split, masks, limit, progress, out)


def evaluate_position(data, *, split: str | None = "test", masks="gt", methods=None, regions=("mask", "box"),
                      seed: int = 0, n_resamples: int = 2000, limit: int | None = None, progress: bool = False,
                      out=None, **kw):
    """Centre errors per method x region with the noise floor (:class:`PositionEvaluator`)."""
    from .position import METHODS

    ev = PositionEvaluator(methods or METHODS, regions, seed=seed, n_resamples=n_resamples, **kw)
    return _one(ev, data, split, masks, limit, progress, out)
