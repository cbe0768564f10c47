"""cr-threshold: Cr range, morphology, contours and the distance-transform watershed split."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from tomatovision.instances import encode_mask
from tomatovision.matching import iou_matrix
from tomatovision.models import get

RED, GREEN, BG = (200, 30, 30), (90, 160, 40), (60, 110, 50)


def disc(h, w, c, r):
    m = np.zeros((h, w), np.uint8)
    cv2.circle(m, c, r, 1, -1)
    return m.astype(bool)


@pytest.fixture
def scene():
    h, w = 120, 220
    img = np.full((h, w, 3), BG, np.uint8)
    a, b, g = disc(h, w, (60, 60), 25), disc(h, w, (100, 60), 25), disc(h, w, (180, 60), 20)
    img[a | b] = RED
    img[g] = GREEN
    img[55:58, 5:12] = RED  # a 3-px speck: removed by the opening
    return img, a & ~b, b, g


def ious(pred, masks):
    return iou_matrix([{"segmentation": i.rle} for i in pred], [{"segmentation": encode_mask(m)} for m in masks],
                      "segm")


def test_touching_fruit_are_split(scene):
    img, a, b, g = scene
    pred = get("cr-threshold").predict(img)
    assert len(pred) == 2 and all(i.class_name == "fruit" for i in pred)
    iou = ious(pred, [a, b])
    assert iou.max(axis=0).min() > 0.85  # each red disc has one instance
    assert sorted(iou.argmax(axis=1).tolist()) == [0, 1]
    assert all(0.9 <= i.score <= 1.0 for i in pred)


def test_without_split_one_blob_and_green_missed(scene):
    img, a, b, g = scene
    pred = get("cr-threshold", split=False).predict(img)
    assert len(pred) == 1
    assert ious(pred, [a | b])[0, 0] > 0.97
    assert ious(pred, [g])[0, 0] == 0.0


def test_bad_arguments():
    with pytest.raises(ValueError, match="no weights"):
        get("cr-threshold", weights="x.pt")
    with pytest.raises(ValueError, match="cr_min"):
        get("cr-threshold", cr_min=200, cr_max=100)
    with pytest.raises(ValueError, match="uint8"):
        get("cr-threshold").predict(np.zeros((10, 10), np.float32))
