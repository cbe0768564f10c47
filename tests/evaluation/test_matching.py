"""Greedy one-to-one mask-IoU matching, FrameMasks, and model predictions through the evaluators."""
import numpy as np
import pytest

from tomatovision.evaluation import ApproachEvaluator, PositionEvaluator, greedy_match, mask_iou, matched_masks, run
from tomatovision.matching import gt_masks
from tomatovision.instances import Instance, Instances

from . import small_dataset


def box(h, w, r0, r1, c0, c1):
    m = np.zeros((h, w), bool)
    m[r0:r1, c0:c1] = True
    return m


def test_greedy_match_takes_predictions_by_score_not_by_iou():
    iou = np.array([[0.60, 0.00],   # pred 0, score 0.9: takes gt 0 although pred 1 overlaps it more
                    [0.95, 0.55],   # pred 1, score 0.8: gt 0 taken -> its next best, gt 1 (0.55)
                    [0.70, 0.90]])  # pred 2, score 0.1: nothing left
    assert greedy_match(iou, [0.9, 0.8, 0.1]) == [(0, 0, 0.6), (1, 1, 0.55)]
    # below the threshold nothing matches; ties in score keep the input order (stable)
    assert greedy_match(iou, [0.9, 0.8, 0.1], threshold=0.97) == []
    assert greedy_match(np.array([[0.7], [0.8]]), [0.5, 0.5]) == [(0, 0, 0.7)]
    with pytest.raises(ValueError):
        greedy_match(np.zeros((2, 1)), [1.0])


def test_mask_iou_matches_pixel_counts():
    a, b = box(20, 20, 0, 10, 0, 10), box(20, 20, 0, 10, 5, 15)  # overlap 50, union 150
    iou = mask_iou([Instance.from_mask("fruit", a)], [Instance.from_mask("fruit", b), Instance.from_mask("fruit", a)])
    assert iou.shape == (1, 2)
    assert iou[0, 0] == pytest.approx(50 / 150) and iou[0, 1] == pytest.approx(1.0)


def test_matched_masks_one_to_one_with_threshold_and_unmatched():
    h, w = 40, 40
    gt = Instances(image_size=(h, w))
    gt.append(Instance.from_mask("fruit", box(h, w, 0, 10, 0, 10), fruit_id=1))
    gt.append(Instance.from_mask("fruit", box(h, w, 20, 30, 20, 30), fruit_id=2))
    gt.append(Instance.from_mask("peduncle", box(h, w, 10, 12, 4, 6), fruit_id=1))
    pred = Instances(image_size=(h, w))
    pred.append(Instance.from_mask("fruit", box(h, w, 0, 10, 1, 10), score=0.9))    # IoU 0.9 with fruit 1
    pred.append(Instance.from_mask("fruit", box(h, w, 0, 10, 0, 10), score=0.7))    # duplicate: fruit 1 taken
    pred.append(Instance.from_mask("fruit", box(h, w, 20, 30, 26, 36), score=0.8))  # IoU 0.25 with fruit 2
    pred.append(Instance.from_mask("fruit", box(h, w, 20, 30, 20, 30), score=0.3))  # below the threshold
    pred.append(Instance.from_mask("peduncle", box(h, w, 30, 34, 0, 3), score=0.6))
    fm = matched_masks(gt, pred, source="fake", score_threshold=0.5)
    f1, f2 = fm.fruit(1), fm.fruit(2)
    assert f1.matched and f1.iou == pytest.approx(0.9) and f1.score == 0.9 and f1.mask.sum() == 90
    assert not f2.matched and f2.mask is None
    assert fm.n_predictions == 3 and fm.n_unmatched_predictions == 2
    assert fm.peduncle().sum() == 12  # the predicted peduncle, not the ground truth's
    assert fm.gt_fruit(2).sum() == 100
    assert gt_masks(gt).peduncle().sum() == 4


class FakeModel:
    """Predicts the ground-truth fruit and peduncle masks of each frame, drops fruit ``drop`` and adds a stray box."""

    name = "fake"
    score_threshold = 0.5

    def __init__(self, ds_path, drop_every: int = 3):
        from tomatovision.data import load

        self.ds = load(ds_path)
        self.by_id = {r["id"]: r for r in self.ds.images}
        self.drop_every = drop_every
        self.dropped = set()

    def predict(self, frame):
        sample = self.ds.sample(self.by_id[frame.frame_id])
        out = Instances(image_size=sample.instances.image_size)
        for k, inst in enumerate(sample.instances):
            if inst.class_name == "fruit" and k % self.drop_every == 0:
                self.dropped.add(inst.fruit_id)
                continue
            if inst.class_name in ("fruit", "peduncle"):
                out.append(Instance(inst.class_name, inst.rle, inst.bbox, score=0.9))
        out.append(Instance.from_mask("fruit", box(*out.image_size, 0, 5, 0, 5), score=0.95))  # false positive
        return out


@pytest.fixture(scope="module")
def ds_path(tmp_path_factory):
    return small_dataset(tmp_path_factory)


def test_model_masks_match_gt_results_and_unmatched_fruits_are_failures(ds_path):
    model = FakeModel(ds_path)
    ev = dict(n_resamples=200, gallery_k=2)
    gt_a, gt_p = run([ApproachEvaluator(**ev), PositionEvaluator(("bbox-mean",), ("mask",), **ev)], ds_path, split=None)
    md_a, md_p = run([ApproachEvaluator(**ev), PositionEvaluator(("bbox-mean",), ("mask",), **ev)], ds_path,
                     split=None, masks=model)
    assert model.dropped
    assert md_a.metrics["masks"] == "fake" and md_a.metrics["matching"]["unmatched_predictions"] == 4  # one a frame
    for gt_res, md_res, col in ((gt_a, md_a, "ellipse.pred"), (gt_p, md_p, "bbox-mean/mask.err_mm")):
        g = gt_res.per_fruit.set_index("fruit_id")
        m = md_res.per_fruit.set_index("fruit_id")
        assert list(g.index) == list(m.index)  # the same scored fruits: scoring is by ground-truth fruit
        lost = m.index.isin(model.dropped)
        assert (~m.loc[lost, "matched"]).all() and m.loc[~lost, "matched"].all()
        assert (m.loc[~lost, "match_iou"] == 1.0).all()
        kept = g.index[~lost]
        assert (g.loc[kept, col] == m.loc[kept, col]).all()  # identical masks give identical estimates
    ok_col = "bbox-mean/mask.ok"
    n_lost = int(md_p.per_fruit["fruit_id"].isin(model.dropped).sum())
    assert n_lost > 0
    mp = md_p.metrics["methods"]["bbox-mean/mask"]
    assert mp["n"] - mp["n_ok"] == n_lost and mp["failure_rate"] == pytest.approx(n_lost / mp["n"])
    assert not md_p.per_fruit.loc[md_p.per_fruit["fruit_id"].isin(model.dropped), ok_col].any()
    lost_a = md_a.per_fruit["fruit_id"].isin(model.dropped)
    assert (md_a.per_fruit.loc[lost_a, "ellipse.pred"] == "unknown").all()
