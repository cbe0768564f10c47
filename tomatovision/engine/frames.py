"""The frame runner: every frame of a dataset split decoded once, a model's predictions made once and matched once,
and every evaluator fed (COCO scoring of the model, the estimators); driven by :func:`tomatovision.engine.execute`
serially, in local processes or on Ray."""
from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable

import numpy as np

from .. import sweep
from ..data import Dataset, DatasetError, load
from ..data.cards import resolve
from ..data.provenance import provenance
from ..matching import gt_masks, matched_masks
from .base import Evaluator, Result
from .execute import Job, execute


_WARMED: "weakref.WeakSet" = weakref.WeakSet()  # models this process has called once (not shipped with them)


def _first_call(model) -> bool:
    """Whether this process has not called ``model`` yet (and, from now on, has)."""
    try:
        if model in _WARMED:
            return False
        _WARMED.add(model)
    except TypeError:  # an object without weak references: warmed again in each chunk (timing only)
        pass
    return True


@dataclass
class FrameJob(Job):
    """One run's work, shipped whole to each worker: the frames, the evaluators and the mask source."""

    ds: Dataset
    records: list[dict]
    evaluators: list[Evaluator]
    model: object | None  # None: the ground-truth masks
    source: str
    score_threshold: float | None  # None with model None
    clock: dict  # seconds per step, added to as frames are processed
    progress: bool

    def __len__(self) -> int:
        return len(self.records)

    def run(self, start: int, stop: int) -> None:
        """Feed frames ``start:stop`` to the evaluators, adding the time of each step to the clock. A model
        predicts once per frame; its raw predictions, latency and matched masks go to every evaluator."""
        from tqdm import tqdm

        ds, model, clock = self.ds, self.model, self.clock
        for rec in tqdm(self.records[start:stop], desc="evaluate", unit="frame", disable=not self.progress):
            t0 = time.perf_counter()
            sample = ds.sample(rec)
            t1 = time.perf_counter()
            clock["decode_s"] += t1 - t0
            if model is None:
                fms = gt_masks(sample.instances)
                t2 = time.perf_counter()
            else:
                if _first_call(model):  # lazy weights, allocators: a warm-up call on a blank frame, not timed
                    model.predict(replace(sample.frame, rgb=np.zeros_like(sample.frame.rgb)))
                    t1 = time.perf_counter()
                pred = model.predict(sample.frame)
                tp = time.perf_counter()
                fms = matched_masks(sample.instances, pred, source=self.source, score_threshold=self.score_threshold)
                fms.predictions, fms.latency_s = pred, tp - t1
                t2 = time.perf_counter()
                clock["predict_s"] += tp - t1
            clock["predict_match_s"] += t2 - t1  # a warm-up call is in neither clock
            for e in self.evaluators:
                e.process(sample, fms)
                t3 = time.perf_counter()
                clock[f"{e.task}_s"] += t3 - t2
                t2 = t3


class MasksUnavailable(ValueError):
    """``masks`` names a model that cannot be had (no model zoo yet, unknown name, failed load)."""


class UnknownModel(MasksUnavailable):
    """``masks`` (``--masks`` / ``--model``) names no registered model: a usage error."""


def unknown_model(name: str, option: str = "--masks") -> UnknownModel | None:
    """An UnknownModel naming ``option`` and the known models when ``name`` is not registered, else None
    (also when the zoo cannot be imported: :func:`load_model` says why)."""
    try:
        from ..models import available
    except ImportError:
        return None
    if name in available():
        return None
    return UnknownModel(f"{option}: unknown model {name!r}; known models: {', '.join(available())} "
                        f"(tomatovision models list)")


def require_labels(ds: Dataset) -> None:
    """Refuse a dataset without a single annotation (an imported recording): there is nothing to score
    against; say how to get predictions or labels for it."""
    if not ds.doc.get("annotations"):
        root = ds.root
        raise DatasetError(ds.annotations_path, "annotations", f"the dataset has no labels (no annotation in its "
                           f"{len(ds.doc.get('images') or [])} images, e.g. an imported recording): nothing to "
                           f"score against. Run 'tomatovision predict {root} --model M --out DIR' to see a model's "
                           f"output on it, or label its frames in 'tomatovision review {root}'")


def open_dataset(data, split: str | None = "test") -> tuple[Dataset, dict]:
    """A Dataset (or a folder / card name, resolved and loaded) cut to ``split``; and its context for reports."""
    if isinstance(data, Dataset):
        ds, name = data, str(data.root)
    else:
        path = resolve(data).resolve()  # absolute: the loader joins a relative root twice
        ds, name = load(path, check_images=False), str(data)  # bad files still raise DatasetError on read
    if split not in (None, "all") and not any("split" in r for r in ds.images):
        raise DatasetError(ds.annotations_path, "images[].split", f"the dataset has no splits; use --split all "
                                                                   f"instead of {split!r}")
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
    err = unknown_model(name)
    if err is not None:
        raise err
    try:
        return get(name, weights=weights, **({"classes": classes} if classes else {}))
    except Exception as e:  # unknown name, missing weights, optional dependency: all user-facing
        raise MasksUnavailable(f"--masks {name!r}: cannot load the model: {type(e).__name__}: {e}") from None


def predictions_model(path, ds: Dataset, classes=None, score_threshold: float | None = None,
                      all_images: list[dict] | None = None, match_by: str = "id"):
    """A COCO results file (``--masks FILE.json``) as a model over the split ``ds``, checked against it
    (``PredictionsFile.check_against``; ``all_images``: the whole dataset's image records; ``match_by``: "id"
    or "file_name", how its records name images)."""
    from ..models.predictions import PredictionsFile, parse_classes

    if isinstance(classes, str):
        classes = parse_classes(classes)
    m = PredictionsFile(path, ds.cat_names, classes, score_threshold, match_by=match_by)
    m.check_against(ds, all_images)
    return m


def is_predictions_file(masks) -> bool:
    return isinstance(masks, (str, Path)) and str(masks).lower().endswith(".json")


def run(evaluators: Iterable[Evaluator], data, *, split: str | None = "test", masks="gt", limit: int | None = None,
        progress: bool = False, score_threshold: float | None = None, workers: int = 1,
        classes=None, weights=None, engine: str = "local", address: str | None = None,
        chunk_size: int | None = None, match_by: str = "id") -> list[Result]:
    """Feed every frame of ``data`` (Dataset, folder or card) to each evaluator; returns their results.

    masks: "gt" (the ground-truth masks), a model name for ``tomatovision.models.get``, a COCO results file
    (``*.json``; ``classes`` maps its categories: tomatovision.models.predictions), a model name with
    ``weights`` (a checkpoint path; ``classes`` maps a yolo-seg / mask-rcnn checkpoint's), or a model object with
    ``predict(frame) -> Instances``; model predictions are matched to the ground truth (:mod:`.matching`) at
    ``score_threshold`` (default: the model's ``score_threshold``, else 0.5). limit: only the first N frames.
    workers: processes; the frames are split in order and the evaluators merged, so results equal a serial run.
    engine: "local" (processes) or "ray" (tasks on the cluster at ``address``; None: a local Ray), same results.
    match_by: how a predictions file names images ("id" or "file_name", :mod:`tomatovision.models.predictions`).
    An evaluator with ``needs_labels`` refuses a dataset without annotations (:func:`require_labels`); each
    evaluator's ``bind(ds, model, score_threshold)`` checks first that it can score the dataset.
    """
    evaluators = list(evaluators)
    ds, ctx = open_dataset(data, split)
    if any(getattr(e, "needs_labels", False) for e in evaluators):
        require_labels(ds)
    model, source = None, "gt"
    if not (isinstance(masks, str) and masks == "gt"):
        if is_predictions_file(masks):
            model = predictions_model(masks, ds, classes, score_threshold, ds.doc.get("images"), match_by)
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
        e.bind(ds, model, thr if model is not None else None)
    records = ds.images if limit is None else ds.images[: int(limit)]
    clock = {"decode_s": 0.0, "predict_s": 0.0, "predict_match_s": 0.0, **{f"{e.task}_s": 0.0 for e in evaluators}}
    job = FrameJob(ds, records, evaluators, model, source, thr if model is not None else None, clock, progress)
    evaluators, clock, how = execute(job, workers=workers, engine=engine, address=address, chunk_size=chunk_size)
    results = []
    for e in evaluators:
        t0 = time.perf_counter()
        res = e.result()
        res.timing = {**_timing(clock, e.task, len(records), time.perf_counter() - t0), "engine": how.as_dict()}
        results.append(res)
    return results


def _timing(clock: dict, task: str, n_frames: int, summary_s: float) -> dict:
    """Seconds per stage and per frame; ``estimator_vs_decode`` = this task's processing time / PNG decoding."""
    n = max(n_frames, 1)
    out = {"frames": n_frames, **{k: round(v, 4) for k, v in clock.items()}, "summary_s": round(summary_s, 4),
           "decode_ms_per_frame": round(1000 * clock["decode_s"] / n, 3),
           "estimators_ms_per_frame": round(1000 * clock[f"{task}_s"] / n, 3)}
    out["estimator_vs_decode"] = round(clock[f"{task}_s"] / clock["decode_s"], 3) if clock["decode_s"] > 0 else None
    return out


