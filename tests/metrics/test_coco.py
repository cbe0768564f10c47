"""COCO metrics: faster-coco-eval and pycocotools agree on tiny inline data, including the edge cases."""
from __future__ import annotations

import numpy as np
import pytest

from tomatovision.instances import Instance, Instances, decode_mask, encode_mask, mask_bbox
from tomatovision.metrics.coco import coco_evaluate, results_from_instances

H = W = 40
CATS = [{"id": 1, "name": "fruit"}, {"id": 2, "name": "peduncle"}, {"id": 3, "name": "main_stem"}]


def box_mask(x, y, w, h):
    m = np.zeros((H, W), bool)
    m[y:y + h, x:x + w] = True
    return m


def gt_ann(aid, img, cat, m, **kw):
    bbox = list(mask_bbox(m))
    return {"id": aid, "image_id": img, "category_id": cat, "segmentation": encode_mask(m), "bbox": bbox,
            "area": float(m.sum()), "iscrowd": 0, **kw}


def result(img, cat, m, score):
    inst = Instance.from_mask({1: "fruit", 2: "peduncle", 3: "main_stem"}[cat], m, score=score)
    return results_from_instances(img, Instances([inst], (H, W)), {"fruit": 1, "peduncle": 2, "main_stem": 3})[0]


@pytest.fixture
def gt():
    images = [{"id": i, "width": W, "height": H, "file_name": f"{i}.png"} for i in (1, 2, 3)]
    anns = [gt_ann(1, 1, 1, box_mask(2, 2, 10, 10)), gt_ann(2, 1, 1, box_mask(20, 20, 12, 12)),
            gt_ann(3, 1, 2, box_mask(5, 14, 2, 6)),  # a peduncle never predicted
            gt_ann(4, 3, 1, box_mask(10, 10, 8, 8))]  # image 2 has no ground truth; image 3 no detection
    return {"images": images, "annotations": anns, "categories": CATS}


@pytest.fixture
def results():
    return [result(1, 1, box_mask(2, 2, 10, 10), 0.9),  # exact
            result(1, 1, box_mask(22, 22, 12, 12), 0.8),  # IoU 100/188 = 0.53: a hit at 0.5, a miss at 0.75
            result(1, 1, box_mask(30, 2, 6, 6), 0.7),  # false positive
            result(2, 1, box_mask(5, 5, 9, 9), 0.6)]  # false positive in an image without ground truth


def flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flat(v, f"{prefix}{k}."))
        elif k != "backend":
            out[prefix + k] = v
    return out


@pytest.mark.parametrize("iou_type", ["bbox", "segm"])
def test_backends_agree(gt, results, iou_type):
    a = flat(coco_evaluate(gt, results, iou_type, backend="faster-coco-eval"))
    b = flat(coco_evaluate(gt, results, iou_type, backend="pycocotools"))
    assert a.keys() == b.keys()
    for k in a:
        if a[k] is None or b[k] is None:
            assert a[k] is b[k], k
        else:
            assert a[k] == pytest.approx(b[k], abs=1e-6), k


def test_hand_computed_values(gt, results):
    m = coco_evaluate(gt, results, "segm")
    # fruit: 3 GT; ranked hits at IoU 0.5: TP, TP, FP, FP -> recall 2/3 at precision 1 -> 67 of 101 points
    assert m["per_class"]["fruit"]["AP50"] == pytest.approx(67 / 101, abs=1e-6)
    # at IoU 0.75 only the exact one counts: recall 1/3 -> 34 of 101 points
    assert m["per_class"]["fruit"]["AP75"] == pytest.approx(34 / 101, abs=1e-6)
    assert m["per_class"]["peduncle"]["AP"] == 0.0  # never predicted
    assert m["per_class"]["main_stem"]["AP"] is None  # no ground truth: undefined, not NaN
    assert m["AP50"] == pytest.approx((67 / 101 + 0.0) / 2, abs=1e-6)  # mean over the defined classes
    assert m["per_size"]["large"]["AP"] is None and m["n_gt"] == 4 and m["n_dt"] == 4


@pytest.mark.parametrize("backend", ["faster-coco-eval", "pycocotools"])
def test_no_detections(gt, backend):
    m = coco_evaluate(gt, [], "bbox", backend=backend)
    assert m["AP"] == 0.0 and m["AP50"] == 0.0 and m["per_class"]["fruit"]["AP50"] == 0.0
    assert m["per_class"]["main_stem"]["AP50"] is None and m["n_dt"] == 0


def test_perfect_and_category_subset(gt):
    res = [result(a["image_id"], a["category_id"], decode_mask(a["segmentation"]), 0.9) for a in gt["annotations"]]
    m = coco_evaluate(gt, res, "segm", cat_ids=[1])
    assert m["AP"] == pytest.approx(1.0) and list(m["per_class"]) == ["fruit"]
    with pytest.raises(ValueError, match="category ids"):
        coco_evaluate(gt, res, "segm", cat_ids=[9])
