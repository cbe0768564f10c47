"""Model metrics: COCO AP (``coco``), matching, precision / recall and PR curves, confusion matrix. The evaluator
that scores a model with them is :class:`tomatovision.evaluation.coco.CocoEvaluator`."""
from .coco import coco_evaluate, results_from_instances
from .confusion import confusion_matrix
from ..matching import Matches, match_image
from .precision_recall import pr_curve, precision_recall, recall_by_attribute, threshold_for_precision

__all__ = ["Matches", "coco_evaluate", "confusion_matrix", "match_image", "pr_curve", "precision_recall",
           "recall_by_attribute", "results_from_instances", "threshold_for_precision"]
