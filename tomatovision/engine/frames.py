"""The frame runner: every frame of a dataset split decoded once, a model's predictions made once and matched once,
and every evaluator fed (COCO scoring of the model, the estimators); driven by :func:`tomatovision.engine.execute`
serially, in local processes or on Ray."""
from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, replace
from typing import Iterable

import numpy as np

from .. import sweep
from ..data import Dataset, DatasetError, load
from ..data.cards import resolve
from ..data.provenance import provenance
from ..matching import gt_masks, matched_masks
from .base import Evaluator, Result
from .execute import Job, execute
from .options import LOCAL, EngineOptions, MaskSource, as_mask_source, operating_threshold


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


@dataclass
class OpenDataset:
    """A dataset opened once for a run (loaded, verified, its provenance computed once): every pass over its
    frames and every stage of the run shares it (``run(..., data=OpenDataset)``)."""

    whole: Dataset
    name: str
    provenance: dict

    def split(self, split: str | None) -> tuple[Dataset, dict]:
        """The split cut (None / "all": every image) and its context for reports."""
        ds = self.whole
        if split not in (None, "all") and not any("split" in r for r in ds.images):
            raise DatasetError(ds.annotations_path, "images[].split", f"the dataset has no splits; use --split all "
                                                                       f"instead of {split!r}")
        info = ds.doc.get("info", {})
        try:
            label_protocol = sweep.protocol_of(info)
        except ValueError as e:
            raise DatasetError(ds.annotations_path, "info.label_protocol", str(e)) from None
        ctx = {"dataset": info.get("card") or self.name, "dataset_path": str(ds.root), "split": split or "all",
               "camera": info.get("camera"), "noise_scale": float(info.get("noise_scale", 1.0)),
               "dataset_classes": sorted(set(ds.cat_names.values())),
               "label_protocol": label_protocol, "provenance": self.provenance}
        return ds.split(split), ctx


def open_run_dataset(data) -> OpenDataset:
    """``data`` (an OpenDataset, a Dataset, or a folder / card name, resolved and loaded) opened once."""
    if isinstance(data, OpenDataset):
        return data
    if isinstance(data, Dataset):
        ds, name = data, str(data.root)
    else:
        path = resolve(data).resolve()  # absolute: the loader joins a relative root twice
        ds, name = load(path, check_images=False), str(data)  # bad files still raise DatasetError on read
    return OpenDataset(ds, name, provenance(ds.root, name, dataset=ds))


def open_dataset(data, split: str | None = "test") -> tuple[Dataset, dict]:
    """A Dataset (or a folder / card name, resolved and loaded) cut to ``split``; and its context for reports."""
    return open_run_dataset(data).split(split)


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


def source_model(source: MaskSource, ds: Dataset, whole: Dataset):
    """The model behind a mask source over the split ``ds`` (None for the ground truth): a zoo model loaded with
    its weights and class map, a predictions file checked against the dataset, or the model object itself."""
    kind = source.kind
    if kind == "gt":
        return None
    if kind == "file":
        return predictions_model(source.masks, ds, source.classes, source.score_threshold, whole.images,
                                 source.match_by)
    if kind == "model":
        return load_model(source.masks, source.weights, source.classes)
    return source.masks


def run(evaluators: Iterable[Evaluator], data, *, split: str | None = "test", masks="gt",
        options: EngineOptions = LOCAL, limit: int | None = None, progress: bool = False,
        chunk_size: int | None = None) -> list[Result]:
    """Feed every frame of ``data`` (an :class:`OpenDataset`, a Dataset, a folder or a card) to each evaluator;
    returns their results.

    masks: a :class:`~.options.MaskSource` (or just its ``masks``: "gt", a model name, a COCO results file, a
    model object with ``predict(frame) -> Instances``); model predictions are matched to the ground truth
    (:mod:`tomatovision.matching`) at :func:`~.options.operating_threshold`. options: how the frames are
    executed (:class:`~.options.EngineOptions`: serial, local processes or Ray; the frames are split in order and
    the evaluators merged, so results equal a serial run). limit: only the first N frames.
    An evaluator with ``needs_labels`` refuses a dataset without annotations (:func:`require_labels`); each
    evaluator's ``bind(ds, model, score_threshold)`` checks first that it can score the dataset.
    """
    evaluators = list(evaluators)
    source = as_mask_source(masks)
    opened = open_run_dataset(data)
    ds, ctx = opened.split(split)
    if any(getattr(e, "needs_labels", False) for e in evaluators):
        require_labels(ds)
    options.apply_threads()
    model = source_model(source, ds, opened.whole)
    thr = None
    if model is not None:
        thr, thr_source = operating_threshold(model, source.score_threshold)
        ctx["score_threshold"] = thr
        describe = getattr(model, "describe", None)
        if callable(describe):  # the threshold in use, not the model's default beside it
            ctx["model"] = {**describe(), "score_threshold": thr, "score_threshold_source": thr_source}
    for e in evaluators:
        e.reset()
        e.context = dict(ctx)
        e.bind(ds, model, thr)
    records = ds.images if limit is None else ds.images[: int(limit)]
    clock = {"decode_s": 0.0, "predict_s": 0.0, "predict_match_s": 0.0, **{f"{e.task}_s": 0.0 for e in evaluators}}
    job = FrameJob(ds, records, evaluators, model, source.name, thr, clock, progress)
    evaluators, clock, how = execute(job, workers=options.workers, engine=options.engine, address=options.address,
                                     chunk_size=chunk_size)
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


