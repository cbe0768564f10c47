"""One call per estimator task: ``evaluate_approach / evaluate_pose / evaluate_position(data, ...)``, each a
single evaluator fed by the frame runner (:func:`tomatovision.engine.frames.run`)."""
from __future__ import annotations

from pathlib import Path

from ..engine.frames import run
from .approach import ApproachEvaluator
from .base import EvaluationResult, Evaluator
from .pose import PoseEvaluator
from .position import PositionEvaluator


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
