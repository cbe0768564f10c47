"""stem-seg: instances from the per-pixel probabilities, a short training run that loads through the zoo and is
scored by evaluate segmentation, and bad checkpoints refused with the file named."""
import numpy as np
import pytest

from tomatovision.models import get, info
from tomatovision.models.stem_seg import CLASSES, instances_from_probs
from tomatovision.synth.generator import generate


def test_instances_are_the_connected_components_of_each_class():
    p = np.zeros((3, 40, 60), np.float32)
    p[0] = 1.0
    p[:, 5:9, 10:30] = np.array([0.1, 0.8, 0.1])[:, None, None]  # one peduncle, 4 x 20 px
    p[:, 20:22, 40:44] = np.array([0.2, 0.7, 0.1])[:, None, None]  # a second one, 8 px
    p[:, 30:31, 0:3] = np.array([0.0, 0.9, 0.1])[:, None, None]  # 3 px: below min_area
    p[:, 10:38, 50:54] = np.array([0.1, 0.2, 0.7])[:, None, None]  # a main stem
    inst = instances_from_probs(p, min_area=8)
    peds = [i for i in inst if i.class_name == "peduncle"]
    stems = [i for i in inst if i.class_name == "main_stem"]
    assert len(peds) == 2 and len(stems) == 1
    big = max(peds, key=lambda i: i.mask.sum())
    assert big.mask.sum() == 80 and big.bbox == (10.0, 5.0, 20.0, 4.0) and big.score == pytest.approx(0.8)
    assert stems[0].mask.sum() == 28 * 4 and CLASSES == ("peduncle", "main_stem")


def test_no_shipped_weights_is_a_clear_status(tmp_path):
    st = info("stem-seg")["status"]
    assert st == "ready" or "train stem-seg" in st or "make weights" in st
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(Exception, match="x.pt"):
        get("stem-seg", weights=bad)


def test_short_training_loads_predicts_and_is_scored(tmp_path):
    from tomatovision.evaluation.coco import evaluate_model
    from tomatovision.training.stem_seg import train

    generate(tmp_path / "ds", 4, seed=2, workers=1, progress=False)
    path = train(tmp_path / "ds", tmp_path / "run", epochs=2, steps_per_epoch=2, batch=2, width=4, split="all",
                 progress=False, threads=1)
    m = get("stem-seg", weights=path, score_threshold=0.5)
    assert m.describe()["weights"] == str(path)
    from tomatovision.data import load
    s = load(tmp_path / "ds")[0]
    pred = m.predict(s.frame)
    assert pred.image_size == s.frame.depth.shape and {i.class_name for i in pred} <= set(CLASSES)
    again, fruit_px = m.predict_with_fruit(s.frame)  # the fruit output (trained by default)
    assert fruit_px.shape == s.frame.depth.shape and fruit_px.dtype == bool and len(again) == len(pred)
    r = evaluate_model(m, tmp_path / "ds", "all", tmp_path / "out", progress=False)
    assert set(r["segm"]["per_class"]) == set(CLASSES) and r["latency_ms"]["n"] == 4
    assert (tmp_path / "out" / "predictions.json").is_file()
    with pytest.raises(ValueError, match="needs an RGBDFrame"):
        m.predict(s.frame.rgb)


def test_two_stage_turns_a_box_mask_into_the_fruit_blob_inside_it():
    from tomatovision.instances import Instance, encode_mask
    from tomatovision.models.two_stage import refine_box_mask, remap

    box = np.zeros((50, 80), bool)
    box[10:30, 20:50] = True
    inst = Instance("fruit", encode_mask(box), (20.0, 10.0, 30.0, 20.0), 0.9, attributes={"mask_from": "box"})
    fruit = np.zeros((50, 80), bool)
    yy, xx = np.mgrid[:50, :80]
    fruit |= ((yy - 20) / 9.5) ** 2 + ((xx - 35) / 14.5) ** 2 <= 1  # the fruit inside the box
    fruit |= ((yy - 12) / 3) ** 2 + ((xx - 47) / 3) ** 2 <= 1  # a neighbour's corner, smaller, also in the box
    out = refine_box_mask(inst, fruit)
    inside = fruit & box
    assert out.mask.sum() < box.sum() and (out.mask <= inside).all() and out.mask[20, 35]
    assert out.score == 0.9 and out.attributes["mask_from"].startswith("box &")
    assert refine_box_mask(inst, np.zeros_like(fruit)) is inst  # nothing found: the box mask stays
    tiny = np.zeros_like(fruit)
    tiny[15:17, 25:27] = True
    assert refine_box_mask(inst, tiny) is inst  # < 30 % of the box: the box mask stays
    assert remap(0.833, 0.833, 0.1) == pytest.approx(0.1) and remap(1.0, 0.833, 0.1) == pytest.approx(1.0)
    assert remap(0.4, 0.833, 0.1) < 0.1 < remap(0.9, 0.833, 0.1)


def test_two_stage_adds_only_the_extra_fruits_no_box_overlaps():
    from tomatovision.instances import Instance, encode_mask
    from tomatovision.matching import box_iou
    from tomatovision.models.two_stage import add_missed

    def inst(x, y, w, h, score):
        m = np.zeros((60, 100), bool)
        m[y:y + h, x:x + w] = True
        return Instance("fruit", encode_mask(m), (float(x), float(y), float(w), float(h)), score)

    a, b, c = inst(0, 0, 10, 10, 1.0), inst(5, 0, 10, 10, 1.0), inst(50, 50, 1, 1, 1.0)
    assert box_iou([a], [b])[0, 0] == pytest.approx(50 / 150) and box_iou([a], [c])[0, 0] == 0
    found = [inst(0, 0, 20, 20, 0.9)]
    extra = [inst(2, 2, 20, 20, 0.8), inst(50, 30, 15, 15, 0.8)]  # the first is the same fruit, the second missed
    out = add_missed(found, extra, src=0.8, dst=0.1)
    assert len(out) == 2 and out[1].bbox == (50.0, 30.0, 15.0, 15.0) and out[1].score == pytest.approx(0.1)
    assert out[1].attributes["mask_from"] == "extra fruit model" and add_missed(found, [], 0.8, 0.1) == found
