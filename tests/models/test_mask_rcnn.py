"""mask-rcnn (torchvision Mask R-CNN): trains here, loads torchvision layouts with a class map, feeds the
estimators; class maps for any checkpoint (models/base.map_classes)."""
from __future__ import annotations

import pytest
import torch

from tomatovision.data import load
from tomatovision.engine.options import MaskSource
from tomatovision.evaluation import ApproachEvaluator, run
from tomatovision.models import available, get, info
from tomatovision.models.base import ModelError, map_classes
from tomatovision.models.mask_rcnn import build, infer_architecture
from tomatovision.models.weights import WeightsError
from tomatovision.synth.generator import generate
from tomatovision.training.faster_rcnn import train


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("mr") / "ds"
    generate(out, 3, seed=8, workers=1, progress=False, splits={"train": 0.67, "test": 0.33})
    return out


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("mr-train")
    return train(data, out, epochs=1, imgsz=160, batch=2, progress=False, kind="mask-rcnn", threads=1)


def test_registered_with_status():
    assert "mask-rcnn" in available()
    i = info("mask-rcnn")
    assert i["classes"] == ["fruit", "peduncle", "main_stem"]
    assert i["weights"] is None and "no shipped weights" in i["status"]  # none shipped yet: says how to train


@pytest.mark.filterwarnings("ignore:.*matches no manifest entry")
def test_trained_checkpoint_loads_predicts_masks_and_feeds_the_estimators(trained, data):
    m = get("mask-rcnn", weights=trained)
    assert m.describe()["architecture"] == "maskrcnn_mobilenet_v3_large_fpn" and m.classes == (
        "fruit", "peduncle", "main_stem")
    s = load(data)[0]
    pred = m.predict(s.frame)
    assert all(i.class_name in m.classes and 0 <= i.score <= 1 and i.mask.shape == (480, 640) for i in pred)
    (res,) = run([ApproachEvaluator(("ellipse",), n_resamples=100)], data, split="all",
                 masks=MaskSource(m, score_threshold=0.05))
    assert res.metrics["matching"]["predicted_fruits"] == sum(
        len([i for i in m.predict(s.frame) if i.class_name == "fruit" and i.score >= 0.05]) for s in load(data))
    assert res.metrics["protocol"]["n_scored"] == len(res.per_fruit) > 0


@pytest.mark.filterwarnings("ignore:.*matches no manifest entry")
def test_torchvision_layouts_and_class_maps(tmp_path):
    net = build("resnet50_fpn", num_classes=3)  # a user's maskrcnn_resnet50_fpn with labels 1 tomato, 2 stem
    sd = net.state_dict()
    assert infer_architecture(sd) == "resnet50_fpn"
    torch.save(sd, tmp_path / "user.pth")
    with pytest.raises(WeightsError, match="name its labels by index"):
        get("mask-rcnn", weights=tmp_path / "user.pth")
    m = get("mask-rcnn", weights=tmp_path / "user.pth", classes="1=fruit,2=main_stem")
    assert m.labels == {1: "fruit", 2: "main_stem"} and m.classes == ("fruit", "main_stem")
    coco = build("resnet50_fpn", num_classes=91).state_dict()  # torchvision's COCO file layout
    torch.save(coco, tmp_path / "coco.pth")
    m = get("mask-rcnn", weights=tmp_path / "coco.pth")
    assert m.head_replaced and m.net.roi_heads.mask_predictor.mask_fcn_logits.out_channels == 4
    fr = {k: v for k, v in sd.items() if not k.startswith("roi_heads.mask_")}
    torch.save(fr, tmp_path / "faster.pth")
    with pytest.raises(ModelError, match="no mask predictor"):
        get("mask-rcnn", weights=tmp_path / "faster.pth")


def test_map_classes():
    names = {0: "tomato", 1: "stem", 2: "leaf"}
    assert map_classes(names, "tomato=fruit,stem=main_stem") == {0: "fruit", 1: "main_stem"}
    assert map_classes(names, {"0": "fruit", "leaf": "-"}) == {0: "fruit"}
    assert map_classes({0: "fruit", 1: "peduncle"}) == {0: "fruit", 1: "peduncle"}
    for spec, msg in ((None, "are not ours"), ("tomato=apple", "not one of ours"), ("pear=fruit", "not a class"),
                      ("tomato", "NAME=CLASS"), ("tomato=-", "keeps no class")):
        with pytest.raises(ModelError, match=msg):
            map_classes(names, spec)


@pytest.mark.filterwarnings("ignore:.*matches no manifest entry")
def test_estimator_cli_takes_a_models_checkpoint(trained, data, tmp_path):
    from click.testing import CliRunner

    from tomatovision.cli import main

    r = CliRunner()
    res = r.invoke(main, ["evaluate", "approach", "--data", str(data), "--split", "all", "--masks", "mask-rcnn",
                          "--weights", str(trained), "--score-threshold", "0.05", "--out", str(tmp_path / "a"),
                          "--no-plots", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "masks mask-rcnn" in res.output
    bad = r.invoke(main, ["evaluate", "approach", "--data", str(data), "--weights", str(trained),
                          "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "--weights is for a model (--masks MODEL" in bad.output
