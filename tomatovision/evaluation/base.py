"""The evaluator interface (detectron2's DatasetEvaluator shape) and the result object every task returns.

``Evaluator.reset()`` clears state, ``process(sample, predictions)`` scores one frame (``predictions``: None for
the ground-truth masks, a model's ``Instances``, or a prepared :class:`~.matching.FrameMasks`), and
``evaluate()`` returns ``{task: {metric: value}}`` (flat scalar metrics); ``result()`` returns the full
:class:`EvaluationResult` (per-fruit table, nested metrics, plots).
"""
from __future__ import annotations

import heapq
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from .. import engine
from ..data import DatasetError
from ..data.sample import Sample
from ..engine import Result
from ..instances import Instances
from ..labels import FruitLabel
from ..matching import FrameMasks, FruitMask, gt_masks, matched_masks


def frame_masks(sample: Sample, predictions) -> FrameMasks:
    """The scoring masks of a frame for ``predictions`` (None = ground truth, Instances, or FrameMasks)."""
    if predictions is None:
        return gt_masks(sample.instances)
    if isinstance(predictions, FrameMasks):
        return predictions
    if isinstance(predictions, Instances):
        return matched_masks(sample.instances, predictions)
    raise TypeError(f"predictions must be None, Instances or FrameMasks, got {type(predictions).__name__}")


def fruit_ids(sample: Sample, lab: FruitLabel, fm: FruitMask) -> dict:
    """The identifying and label columns shared by every task's per-fruit table."""
    return {"image_id": sample.image_id, "fruit_id": lab.fruit_id, "file_name": sample.file_name,
            "split": sample.split, "category": lab.category, "approach": lab.approach,
            "fruit_type": lab.fruit_type, "ripeness": lab.ripeness, "distance_m": round(lab.distance_m, 5),
            "visible_fraction": round(lab.visible_fraction, 4), "matched": fm.matched,
            "match_iou": None if fm.iou is None else round(fm.iou, 4), "match_score": fm.score}


@dataclass(order=True)
class _Entry:
    key: tuple
    item: Any = field(compare=False)


class WorstK:
    """The k entries of largest badness seen (ties: earliest kept); ``make`` builds an entry only if it gets in."""

    def __init__(self, k: int = 12) -> None:
        self.k, self._heap, self._n = int(k), [], 0

    def offer(self, badness: float, make: Callable[[], Any]) -> None:
        self._n += 1
        if self.k <= 0 or not math.isfinite(badness):
            return
        key = (float(badness), -self._n)
        if len(self._heap) < self.k:
            heapq.heappush(self._heap, _Entry(key, make()))
        elif key > self._heap[0].key:
            heapq.heapreplace(self._heap, _Entry(key, make()))

    def merge(self, other: "WorstK") -> None:
        """Fold in another's entries as if its offers had come after ours (same result as one serial run)."""
        for e in other._heap:
            key = (e.key[0], e.key[1] - self._n)
            if len(self._heap) < self.k:
                heapq.heappush(self._heap, _Entry(key, e.item))
            elif key > self._heap[0].key:
                heapq.heapreplace(self._heap, _Entry(key, e.item))
        self._n += other._n

    def items(self) -> list:
        """Worst first."""
        return [e.item for e in sorted(self._heap, reverse=True)]


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")


def reason_counts(reasons) -> dict[str, int]:
    """Failure reasons -> count, numbers replaced by '#' so that "radius 505044.8 mm" and "radius 889.9 mm"
    count as one kind of failure."""
    out: dict[str, int] = {}
    for r in reasons:
        key = _NUMBER.sub("#", str(r))
        out[key] = out.get(key, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: (-kv[1], kv[0])))


class EvaluationResult(Result):
    """An estimator task's result: per-fruit table (``per_fruit``, one row per scored fruit), nested
    ``metrics``, plots and a text table."""

    def __init__(self, per_fruit: pd.DataFrame, metrics: dict, gallery: dict[str, list] | None = None,
                 extra_tables: dict[str, pd.DataFrame] | None = None):
        super().__init__(metrics)
        self.per_fruit = per_fruit
        self.gallery = gallery or {}
        self.extra_tables = extra_tables or {}

    def __str__(self) -> str:
        from . import report_table

        return report_table.format_result(self)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.task}: {len(self.per_fruit)} fruits>"

    def save(self, out_dir: str | Path, plots: bool = True) -> dict[str, Path]:
        """metrics.json, report.txt, timing.json and the PNGs (Result.save), plus per_fruit.csv and any extra
        tables."""
        out = Path(out_dir)
        paths = super().save(out, plots)
        paths["per_fruit"] = out / "per_fruit.csv"
        self.per_fruit.to_csv(paths["per_fruit"], index=False)
        for name, table in self.extra_tables.items():
            paths[name] = out / f"{name}.csv"
            table.to_csv(paths[name], index=False)
        return paths


class Evaluator(engine.Evaluator):
    """An estimator evaluator: ``process(sample, predictions)`` scores the fruits of one frame (``predictions``:
    None for the ground-truth masks, a model's ``Instances``, or prepared :class:`~.matching.FrameMasks`)."""

    counters = ("n_frames", "n_predictions", "n_unmatched_predictions")
    needs_depth = False  # pose / position: every image must have a depth file
    needs_3d = True  # the fruits carry 3-D labels (annotations[].fruit_3d)
    needs_labels = True  # a dataset without annotations is refused first (engine.frames.require_labels)

    def bind(self, ds, model=None, score_threshold: float | None = None) -> None:
        """Called by the runner before the first frame: check that ``ds`` can be scored (``model``: the mask
        source, None for the ground truth)."""
        self.check(ds)

    def check(self, ds) -> None:
        """Raise DatasetError (naming the file and field) when ``ds`` cannot be scored by this evaluator."""
        if self.needs_depth and not ds.has_depth:
            raise DatasetError(ds.annotations_path, "images[].depth_file", "pose and position need depth images; "
                               "some images of this dataset have none")
        anns = [a for r in ds.images for a in ds.anns.get(r["id"], [])]
        if self.needs_3d and not any("fruit_3d" in a for a in anns):
            n_est = sum("estimated_3d" in a for a in anns)
            why = (f"; {n_est} fruits carry only estimated 3-D fields (estimated_3d, label_source \"estimated\": "
                   "the estimators' own output from `tomatovision review`), and scoring the estimators against "
                   "them would be circular" if n_est else "")
            raise DatasetError(ds.annotations_path, "annotations[].fruit_3d", "no fruit in this split has a 3D "
                               f"label{why}; the estimator evaluations score against labels from the scene's "
                               "geometry (datasets without them: evaluate segmentation|detection; `tomatovision "
                               "predict DATA --model M --out DIR` runs the estimators without scoring them)")

    def _begin_frame(self, sample: Sample, predictions) -> FrameMasks:
        """Common per-frame bookkeeping: the scoring masks and the matching counts."""
        fms = frame_masks(sample, predictions)
        self.n_frames += 1
        self.source = fms.source
        self.n_predictions += fms.n_predictions
        self.n_unmatched_predictions += fms.n_unmatched_predictions
        return fms

    def merge(self, other: "Evaluator") -> None:
        source = other.source if other.n_frames else self.source
        super().merge(other)
        self.source = source

    def _reset_common(self) -> None:
        self.n_frames = 0
        self.source = "gt"
        self.n_predictions = 0
        self.n_unmatched_predictions = 0

    def _header(self, n_resamples: int, seed: int) -> dict:
        """The metrics.json fields every task shares."""
        head = {"task": self.task, **self.context, "masks": self.source, "n_frames": self.n_frames,
                "bootstrap": {"n_resamples": n_resamples, "seed": seed, "level": 0.95,
                              "method": "BCa (percentile where BCa is undefined); Wilson for proportions"}}
        if self.source != "gt":
            head["matching"] = {"iou_threshold": 0.5, "predicted_fruits": self.n_predictions,
                                "unmatched_predictions": self.n_unmatched_predictions}
        return head
