"""Evaluation of the estimators against the dataset labels (docs/evaluation.md).

``evaluate_approach / evaluate_pose / evaluate_position(data, split=..., masks="gt"|MODEL, out=...)`` return
result objects (``str(result)`` is a table; ``result.per_fruit`` a DataFrame, ``result.metrics`` a dict,
``result.plot(out_dir)``, ``result.save(out_dir)``). The evaluators follow detectron2's shape:
``reset() / process(sample, predictions) / evaluate() -> {task: {metric: value}}``; :func:`run` feeds
several of them from one pass over the frames.
"""
from .approach import ApproachEvaluation, ApproachEvaluator
from .base import EvaluationResult, Evaluator
from .bootstrap import Interval, bootstrap_ci, bootstrap_stats, mean_of_groups_ci
from ..matching import FrameMasks, greedy_match, gt_masks, mask_iou, matched_masks
from .pose import PoseEvaluation, PoseEvaluator
from .position import PositionEvaluation, PositionEvaluator
from .api import evaluate_approach, evaluate_pose, evaluate_position
from ..engine.frames import MasksUnavailable, open_dataset, run

__all__ = [
    "ApproachEvaluation", "ApproachEvaluator", "EvaluationResult", "Evaluator", "FrameMasks", "Interval",
    "MasksUnavailable", "PoseEvaluation", "PoseEvaluator", "PositionEvaluation", "PositionEvaluator",
    "bootstrap_ci", "bootstrap_stats", "evaluate_approach", "evaluate_pose", "evaluate_position", "greedy_match",
    "gt_masks", "mask_iou", "matched_masks", "mean_of_groups_ci", "open_dataset", "run",
]
