"""The evaluator life cycle (detectron2's ``DatasetEvaluator`` plus ``merge``) and the result base class."""
from __future__ import annotations

import json
import math
from abc import ABC, abstractmethod
from collections import Counter
from pathlib import Path

import numpy as np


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


class Result(ABC):
    """What an evaluator returns: nested ``metrics`` (metrics.json), ``flat()`` scalars, ``save()``, ``plot()``,
    a readable ``__str__``; ``timing`` is set by the runner (timing.json)."""

    task = ""

    def __init__(self, metrics: dict):
        self.metrics = jsonable(metrics)
        self.timing: dict = {}

    def flat(self) -> dict[str, dict[str, float]]:
        """detectron2-style ``{task: {metric: value}}`` of the scalar metrics."""
        return {self.task: flatten(self.metrics)}

    @property
    def scalars(self) -> dict[str, float]:
        """The flat ``{"a/b/c": value}`` scalar metrics."""
        return flatten(self.metrics)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.task}>"

    @abstractmethod
    def plot(self, out_dir: str | Path) -> list[Path]:
        """Write this result's PNG figures to ``out_dir``; returns their paths."""

    def save(self, out_dir: str | Path, plots: bool = True) -> dict[str, Path]:
        """Write metrics.json, report.txt, timing.json and (unless ``plots`` is False) the PNGs."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"metrics": out / "metrics.json", "report": out / "report.txt"}
        paths["metrics"].write_text(json.dumps(self.metrics, indent=2, allow_nan=False) + "\n")
        paths["report"].write_text(str(self) + "\n")
        if self.timing:
            paths["timing"] = out / "timing.json"
            paths["timing"].write_text(json.dumps(jsonable(self.timing), indent=2) + "\n")
        if plots:
            for p in self.plot(out):
                paths[p.stem] = p
        return paths


class Evaluator(ABC):
    """The contract every evaluator keeps (detectron2's DatasetEvaluator shape, with a merge for split runs):

    * ``bind(ds, model, score_threshold)``: called once by the runner before the first item, with the dataset
      split, the model (None: ground-truth masks) and the operating threshold; refuse what cannot be scored;
    * ``reset()``: forget every processed item (also run by ``__init__``; what it creates is the merged state);
    * ``process(item, ...)``: score one item (a frame with its masks, or one control trial's row);
    * ``merge(other)``: fold in a copy that processed the following items (workers, Ray tasks);
    * ``result()``: the :class:`Result` of the items processed so far; ``evaluate()`` its flat scalars.

    ``context`` (dataset, split, mask source ...) is set by the runner and copied into the metrics."""

    task = ""
    counters: tuple[str, ...] = ()  # numeric attributes that ``merge`` adds up
    local_only: tuple[str, ...] = ()  # attributes kept in the driver: not pickled to workers or back

    def __getstate__(self) -> dict:
        state = dict(vars(self))
        for name in self.local_only:
            state.pop(name, None)
        return state

    def __init__(self) -> None:
        self.context: dict = {}
        before = set(vars(self))
        self.reset()
        self._state = tuple(k for k in vars(self) if k not in before)  # what reset() creates: merged

    def bind(self, ds, model=None, score_threshold: float | None = None) -> None:
        """Check, before the first item, that ``ds`` can be scored with ``model``'s masks (default: anything)."""

    @abstractmethod
    def reset(self) -> None:
        """Forget every processed item."""

    @abstractmethod
    def process(self, *args, **kwargs) -> None:
        """Score one item (a frame with its predictions, or one control trial)."""

    @abstractmethod
    def result(self) -> Result:
        """The full result of the items processed so far."""

    def evaluate(self) -> dict[str, dict[str, float]]:
        return self.result().flat()

    def merge(self, other: "Evaluator") -> None:
        """Fold in the state of an evaluator of the same kind that processed the *following* items, so a split
        run (items cut in order into chunks) gives exactly the serial result. Only the state ``reset()`` creates
        is merged (configuration is left alone): lists are concatenated, Counters and the ``counters`` added,
        objects with their own ``merge`` (and dicts of them) merged."""
        if type(other) is not type(self):
            raise TypeError(f"cannot merge {type(other).__name__} into {type(self).__name__}")
        for name in self._state:
            value, mine = getattr(other, name, None), getattr(self, name, None)
            if isinstance(value, list) and isinstance(mine, list):
                mine.extend(value)
            elif isinstance(value, Counter) and isinstance(mine, Counter):
                mine.update(value)
            elif name in self.counters:
                setattr(self, name, mine + value)
            elif hasattr(value, "merge") and type(value) is type(mine):
                mine.merge(value)
            elif isinstance(value, dict) and isinstance(mine, dict) and value and all(
                    hasattr(v, "merge") for v in value.values()):
                for k, w in value.items():
                    mine[k].merge(w)
