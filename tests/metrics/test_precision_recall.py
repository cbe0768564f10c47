"""Matching, precision / recall at a threshold, PR curves and the confusion matrix on hand-made boxes."""
from __future__ import annotations

import numpy as np
import pytest

from tomatovision.metrics.confusion import confusion_matrix
from tomatovision.matching import Matches, match_image
from tomatovision.metrics.precision_recall import (plot_pr, pr_curve, precision_recall, recall_by_attribute,
                                                   threshold_for_precision)


def g(cls, box, **kw):
    return {"class_name": cls, "bbox": box, **kw}


def d(cls, box, score):
    return {"class_name": cls, "bbox": box, "score": score}


GTS = [g("fruit", [0, 0, 10, 10], attributes={"ripeness": "red"}),
       g("fruit", [20, 0, 10, 10], attributes={"ripeness": "green"}),
       g("fruit", [40, 0, 10, 10], attributes={"ripeness": "red"}),
       g("peduncle", [0, 20, 4, 8]),
       g("fruit", [60, 0, 10, 10], iscrowd=1)]  # an ignore region
DTS = [d("fruit", [0, 0, 10, 10], 0.9),  # hit
       d("fruit", [1, 0, 10, 10], 0.8),  # duplicate of the first: a false positive
       d("fruit", [40, 1, 10, 10], 0.6),  # hit (IoU 0.82)
       d("fruit", [80, 0, 10, 10], 0.3),  # false positive
       d("fruit", [60, 0, 10, 10], 0.95),  # on the ignore region: dropped
       d("peduncle", [20, 0, 10, 10], 0.7)]  # covers a fruit with the wrong class


@pytest.fixture
def m() -> Matches:
    return match_image(GTS, DTS, "bbox")


def test_precision_recall_at_threshold(m):
    r = precision_recall(m, 0.5, "fruit")
    assert (r["tp"], r["fp"], r["fn"], r["n_gt"]) == (2, 1, 1, 3)
    assert r["precision"] == pytest.approx(2 / 3, abs=1e-6) and r["recall"] == pytest.approx(2 / 3, abs=1e-6)
    a = precision_recall(m, 0.0)
    assert (a["tp"], a["fp"], a["fn"]) == (2, 3, 2)
    assert precision_recall(m, 0.99)["precision"] is None  # nothing predicted: undefined, not NaN
    assert recall_by_attribute(m, 0.5, "ripeness") == {"green": {"recall": 0.0, "n_gt": 1},
                                                      "red": {"recall": 1.0, "n_gt": 2}}


def test_pr_curve_and_threshold(m, tmp_path):
    c = pr_curve(m, "fruit")
    assert c["score"] == [0.9, 0.8, 0.6, 0.3]
    assert c["precision"] == pytest.approx([1.0, 0.5, 2 / 3, 0.5], abs=1e-6)
    assert c["recall"] == pytest.approx([1 / 3, 1 / 3, 2 / 3, 2 / 3], abs=1e-6)
    assert threshold_for_precision(m, 0.6, "fruit") == 0.6
    assert threshold_for_precision(m, 1.0, "fruit") == 0.9
    p = plot_pr({"fruit": c}, tmp_path / "pr.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_confusion_matrix():
    c = confusion_matrix([(GTS, DTS)], ["fruit", "peduncle"], "bbox", 0.5, threshold=0.5)
    assert c["labels"] == ["fruit", "peduncle", "background"]
    # rows: ground truth; columns: predicted. fruit: 2 right, 1 taken for a peduncle; the peduncle missed;
    # the duplicate fruit box is a background false positive; the ignore-region box is not counted
    assert c["matrix"] == [[2, 1, 0], [0, 0, 1], [1, 0, 0]]
    assert np.asarray(confusion_matrix([([], [])], ["fruit"])["matrix"]).sum() == 0


def test_confidence_curves_and_best_f1():
    from tomatovision.metrics.precision_recall import confidence_curves

    # 4 ground truths; detections scored 0.9 hit, 0.8 miss, 0.7 hit, 0.6 hit
    c = {"score": [0.9, 0.8, 0.7, 0.6], "precision": [1.0, 0.5, 2 / 3, 0.75], "recall": [0.25, 0.25, 0.5, 0.75],
         "n_gt": 4}
    cc = confidence_curves(c)
    f1 = [2 * p * r / (p + r) for p, r in zip(c["precision"], c["recall"])]
    assert cc["f1"] == pytest.approx(f1, abs=1e-6)
    assert cc["best_f1_threshold"] == 0.6 and cc["best_f1"] == pytest.approx(0.75)
    assert confidence_curves({"score": [], "precision": [], "recall": [], "n_gt": 0})["best_f1"] is None
