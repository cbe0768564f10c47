"""The evaluator interface (detectron2's DatasetEvaluator shape) and the result object every task returns.

``Evaluator.reset()`` clears state, ``process(sample, predictions)`` scores one frame (``predictions``: None for
the ground-truth masks, a model's ``Instances``, or a prepared :class:`~.matching.FrameMasks`), and
``evaluate()`` returns ``{task: {metric: value}}`` (flat scalar metrics); ``result()`` returns the full
:class:`EvaluationResult` (per-fruit table, nested metrics, plots).
"""
from __future__ import annotations

import heapq
import json
import math
import re
from abc import ABC, abstractmethod
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from ..data.sample import Sample
from ..instances import Instances
from ..labels import FruitLabel
from .matching import FrameMasks, FruitMask, gt_masks, matched_masks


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


def jsonable(x):
    """Plain JSON types (numpy scalars, tuples); non-finite floats become None (metrics never hold NaN)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    return x if x is None or isinstance(x, str) else str(x)  # paths and the like


def flatten(d: dict, prefix: str = "") -> dict[str, float]:
    """Scalar leaves of a nested dict as {"a/b/c": value} (lists and strings are left out)."""
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "/"))
        elif isinstance(v, (bool, np.bool_)):
            continue
        elif isinstance(v, (int, float, np.integer, np.floating)):
            out[name] = float(v)
    return out


class EvaluationResult(ABC):
    """Per-fruit table (``per_fruit``, one row per scored fruit), nested ``metrics``, plots and a text table."""

    task = ""

    def __init__(self, per_fruit: pd.DataFrame, metrics: dict, gallery: dict[str, list] | None = None,
                 extra_tables: dict[str, pd.DataFrame] | None = None):
        self.per_fruit = per_fruit
        self.metrics = jsonable(metrics)
        self.gallery = gallery or {}
        self.extra_tables = extra_tables or {}
        self.timing: dict = {}  # wall-clock seconds per stage (set by the runner; written to timing.json)

    def __str__(self) -> str:
        from . import report_table

        return report_table.format_result(self)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.task}: {len(self.per_fruit)} fruits>"

    def flat(self) -> dict[str, dict[str, float]]:
        """detectron2-style ``{task: {metric: value}}`` of the scalar metrics."""
        return {self.task: flatten(self.metrics)}

    @abstractmethod
    def plot(self, out_dir: str | Path) -> list[Path]:
        """Write this task's PNG figures to ``out_dir``; returns their paths."""

    def save(self, out_dir: str | Path, plots: bool = True) -> dict[str, Path]:
        """Write metrics.json, per_fruit.csv (and any extra tables) and, unless ``plots`` is False, the PNGs."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"metrics": out / "metrics.json", "per_fruit": out / "per_fruit.csv"}
        paths["metrics"].write_text(json.dumps(self.metrics, indent=2, allow_nan=False) + "\n")
        self.per_fruit.to_csv(paths["per_fruit"], index=False)
        for name, table in self.extra_tables.items():
            paths[name] = out / f"{name}.csv"
            table.to_csv(paths[name], index=False)
        (out / "report.txt").write_text(str(self) + "\n")
        paths["report"] = out / "report.txt"
        if self.timing:
            paths["timing"] = out / "timing.json"
            paths["timing"].write_text(json.dumps(jsonable(self.timing), indent=2) + "\n")
        if plots:
            for p in self.plot(out):
                paths[p.stem] = p
        return paths


class Evaluator(ABC):
    """reset() / process(sample, predictions) / evaluate() -> {task: {metric: value}} (detectron2's shape)."""

    task = ""

    def __init__(self) -> None:
        self.context: dict = {}  # dataset, split, masks: set by the runner, copied into metrics.json
        self.reset()

    def _begin_frame(self, sample: Sample, predictions) -> FrameMasks:
        """Common per-frame bookkeeping: the scoring masks and the matching counts."""
        fms = frame_masks(sample, predictions)
        self.n_frames += 1
        self.source = fms.source
        self.n_predictions += fms.n_predictions
        self.n_unmatched_predictions += fms.n_unmatched_predictions
        return fms

    def merge(self, other: "Evaluator") -> None:
        """Fold in the state of an evaluator of the same kind that processed the *following* frames, so a
        parallel run (frames split in order across processes) gives exactly the serial result."""
        if type(other) is not type(self):
            raise TypeError(f"cannot merge {type(other).__name__} into {type(self).__name__}")
        self.n_frames += other.n_frames
        self.n_predictions += other.n_predictions
        self.n_unmatched_predictions += other.n_unmatched_predictions
        self.source = other.source if other.n_frames else self.source
        for name, value in vars(other).items():
            mine = getattr(self, name, None)
            if isinstance(value, list) and isinstance(mine, list):
                mine.extend(value)
            elif isinstance(value, Counter) and isinstance(mine, Counter):
                mine.update(value)
            elif hasattr(value, "merge") and type(value) is type(mine):
                mine.merge(value)
            elif isinstance(value, dict) and isinstance(mine, dict) and value and all(
                    isinstance(v, WorstK) for v in value.values()):
                for k, w in value.items():
                    mine[k].merge(w)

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

    @abstractmethod
    def reset(self) -> None:
        """Forget every processed frame."""

    @abstractmethod
    def process(self, sample: Sample, predictions=None) -> None:
        """Score the fruits of one frame (``predictions``: None, Instances or FrameMasks)."""

    @abstractmethod
    def result(self) -> EvaluationResult:
        """The full result of the frames processed so far."""

    def evaluate(self) -> dict[str, dict[str, float]]:
        return self.result().flat()
