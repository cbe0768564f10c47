"""Pretrained backbones (models/backbones.py): the registry package's ImageNet weights load, BatchNorm is
frozen, the detection body returns strides 8 / 16 / 32; the EfficientNet-Lite0 Faster R-CNN round-trips."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from tomatovision.models import weights as W
from tomatovision.models.backbones import efficientnet_body, efficientnet_lite, weights_file
from tomatovision.models.faster_rcnn import FasterRCNN, infer_architecture


def test_imagenet_weights_come_from_the_locked_package():
    p = weights_file("lite0")
    assert p.endswith("efficientnet-lite0-57934424.pth")
    net = efficientnet_lite("lite0").eval()
    sd = torch.load(p, map_location="cpu", weights_only=True)
    assert torch.equal(net._conv_stem.weight, sd["_conv_stem.weight"])
    # an ImageNet network: a constant grey image is no class in particular, a real image's logits differ from it
    x = torch.zeros(1, 3, 224, 224)
    with torch.inference_mode():
        p = net(x).softmax(-1)
    assert p.shape == (1, 1000) and float(p.max()) < 0.9


def test_detection_body_strides_and_frozen_bn():
    from torchvision.ops.misc import FrozenBatchNorm2d

    body = efficientnet_body("lite0")
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in body.modules())
    assert any(isinstance(m, FrozenBatchNorm2d) for m in body.modules())
    assert not any(p.requires_grad for p in body.stem.parameters())
    with torch.inference_mode():
        out = body(torch.zeros(1, 3, 256, 320))
    assert [tuple(v.shape) for v in out.values()] == [(1, 40, 32, 40), (1, 112, 16, 20), (1, 320, 8, 10)]


def test_lite0_faster_rcnn_checkpoint_roundtrip(tmp_path):
    m = FasterRCNN(untrained=True, arch="efficientnet_lite0_fpn", min_size=128, device="cpu")
    sd = m.net.state_dict()
    assert infer_architecture(sd) == "efficientnet_lite0_fpn"
    p = W.save_checkpoint(tmp_path / "m.pt", sd, {"model": "faster-rcnn", "classes": ["fruit"], "min_size": 128},
                          half=False)
    m2 = FasterRCNN(weights=p, device="cpu", score_threshold=0.5)
    assert m2.arch == "efficientnet_lite0_fpn"
    for k, v in m2.net.state_dict().items():
        assert torch.equal(v, sd[k]), k
    rgb = np.random.default_rng(0).integers(0, 255, (96, 128, 3), np.uint8)
    a, b = m.predict(rgb), m2.predict(rgb)
    assert len(a) == len(b)


def test_multi_dataset_order_and_mosaic():
    from tomatovision.training.faster_rcnn import epoch_order, mosaic, parse_data

    assert parse_data("a,b@3") == [("a", None), ("b", 3)]
    with pytest.raises(ValueError, match="positive integer"):
        parse_data("a@0")
    rng = np.random.default_rng(0)
    order = epoch_order([4, 10], [None, 3], rng)
    assert len(order) == 7 and set(range(4)) <= set(order.tolist()) and all(4 <= i < 14 for i in order if i >= 4)
    imgs = [np.full((40, 60, 3), k, np.uint8) for k in range(4)]
    tg = [{"boxes": np.array([[10, 10, 30, 30]], np.float32), "labels": np.array([1]), "rles": []} for _ in range(4)]
    img, t = mosaic(imgs, tg, [0, 1, 2, 3], rng)
    assert img.shape == (40, 60, 3) and len(t["boxes"]) == 4
    w = t["boxes"][:, 2] - t["boxes"][:, 0]
    assert np.allclose(w, 10.0)  # each quarter holds its image at half size
    assert img[5, 35, 0] == 1 and img[25, 5, 0] == 2  # the second image top right, the third bottom left
