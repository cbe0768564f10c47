"""unet-seg: fruit edge / core targets, touching fruits split where their cores are, the ground truth's own
targets decoded back into its instances, a short training run through the zoo, bad checkpoints refused."""
import numpy as np
import pytest

from tomatovision.models import get
from tomatovision.models.unet_seg import CORE, EDGE, core_mask, core_radius, fruit_instances
from tomatovision.synth.generator import generate


def _probs(label: np.ndarray) -> np.ndarray:
    return np.eye(5, dtype=np.float32)[label].transpose(2, 0, 1)


def _disc(shape, cy, cx, r):
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    return (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r


def test_core_is_the_interior_farther_than_the_edge_band():
    m = _disc((80, 80), 40, 40, 20)
    c = core_mask(m)
    assert core_radius(m.sum()) == pytest.approx(0.2 * np.sqrt(m.sum() / np.pi))  # 4 px for r = 20
    assert c.sum() == pytest.approx(np.pi * 16 ** 2, rel=0.08) and (c <= m).all()
    thin = np.zeros((20, 20), bool)
    thin[5:7, 2:18] = True  # 2 px wide: no pixel is 1.5 px inside, its middle line is kept
    assert core_mask(thin).any() and core_radius(1.0) == 1.5 and core_radius(1e6) == 6.0


def test_touching_fruits_are_split_and_grown_back():
    shape = (80, 120)
    a, b = _disc(shape, 40, 40, 20), _disc(shape, 40, 78, 19) & ~_disc(shape, 40, 40, 20)  # they touch
    label = np.zeros(shape, np.int64)
    for m in (a, b):
        label[m] = EDGE
        label[core_mask(m)] = CORE
    out = fruit_instances(_probs(label), label)
    assert len(out) == 2
    for gt in (a, b):
        iou = max((i.mask & gt).sum() / (i.mask | gt).sum() for i in out)
        assert iou > 0.95
    assert all(i.class_name == "fruit" and i.score == pytest.approx(1.0) for i in out)
    union = np.zeros(shape, bool)
    for i in out:
        assert not (union & i.mask).any()  # every pixel goes to one fruit
        union |= i.mask
    label[label == CORE] = EDGE  # no core: nothing is claimed as a fruit
    assert len(fruit_instances(_probs(label), label)) == 0


def test_ground_truth_targets_decode_into_its_instances(tmp_path):
    """The training targets of generated frames, decoded as if predicted, give back >= 95 % of the fruits at
    IoU 0.5 (what is lost is fruit cut in pieces by a leaf, each piece its own core)."""
    from tomatovision.data import load
    from tomatovision.training.stem_seg import load_frames

    generate(tmp_path / "ds", 6, seed=4, workers=1, progress=False)
    xs, ys, _ = load_frames(tmp_path / "ds", "all", fruit_instances=True)
    found = total = 0
    for s, y in zip(load(tmp_path / "ds"), ys):
        got = fruit_instances(_probs(y.astype(np.int64)), y.astype(np.int64))
        gts = [g.mask for g in s.instances if g.class_name == "fruit"]
        total += len(gts)
        for g in gts:
            found += any((i.mask & g).sum() / (i.mask | g).sum() >= 0.5 for i in got)
    assert total >= 15 and found / total >= 0.95


def test_short_training_gives_a_unet_seg_with_fruit_instances(tmp_path):
    from tomatovision.data import load
    from tomatovision.training.stem_seg import train

    generate(tmp_path / "ds", 3, seed=2, workers=1, progress=False)
    parts = train(tmp_path / "ds", tmp_path / "parts", epochs=2, steps_per_epoch=1, batch=2, width=4, split="all",
                  progress=False, threads=1)
    with pytest.raises(Exception, match="without fruit instances"):
        get("unet-seg", weights=parts, score_threshold=0.5)
    path = train(tmp_path / "ds", tmp_path / "run", epochs=2, steps_per_epoch=2, batch=2, width=4, split="all",
                 progress=False, threads=1, fruit_instances=True, init=parts, depth_dropout=0.5, scale=(0.5, 1.6),
                 photo_aug=True, levels=6)  # two more levels than its init: those start fresh
    m = get("unet-seg", weights=path, score_threshold=0.5)
    assert m.classes == ("fruit", "peduncle", "main_stem") and m.describe()["weights"] == str(path)
    s = load(tmp_path / "ds")[0]
    pred, fruit_px = m.predict_with_fruit(s.frame)
    assert pred.image_size == s.frame.depth.shape and {i.class_name for i in pred} <= set(m.classes)
    assert fruit_px.shape == s.frame.depth.shape
    assert m.net.levels == 6 and m.meta["levels"] == 6
    from dataclasses import replace

    intr = replace(s.frame.intrinsics, width=630, height=470)
    odd = s.frame.__class__(s.frame.rgb[:470, :630].copy(), s.frame.depth[:470, :630].copy(), intr, 0)
    assert m.probabilities(odd).shape == (5, 470, 630)  # padded to a multiple of 32 and cropped back
    assert m.meta["fruit_instances"] and m.meta["recipe"]["scale"] == [0.5, 1.6] and m.meta["init_weights"] == str(parts)
