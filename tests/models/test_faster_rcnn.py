"""faster-rcnn: untrained build, COCO checkpoint with a replaced head, own checkpoints, manifest checks."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tomatovision.models import WeightsError, get
from tomatovision.models import weights as W
from tomatovision.models.faster_rcnn import FasterRCNN, build

COCO_FILE = "fasterrcnn_resnet50_fpn_coco-258fb6c6.pth"


@pytest.fixture
def weights_dir(tmp_path, monkeypatch):
    d = tmp_path / "weights"
    d.mkdir()
    monkeypatch.setenv("TOMATOVISION_WEIGHTS", str(d))
    return d


def entry(name, file, sha, classes=("fruit",), default=True):
    return {"name": name, "model": "faster-rcnn", "file": file, "architecture": "fasterrcnn_mobilenet_v3_large_fpn",
            "classes": list(classes), "input_size": 64, "dataset": {"card": "test", "split": "train"},
            "command": "test", "sha256": sha, "metrics": {}, "default": default}


@pytest.fixture(scope="module")
def small_ckpt(tmp_path_factory):
    """A randomly initialised mobilenet checkpoint (fp16) at min_size 64."""
    m = FasterRCNN(untrained=True, min_size=64, max_size=96, seed=3)
    p = tmp_path_factory.mktemp("ck") / "small.pt"
    W.save_checkpoint(p, m.net.state_dict(), {"classes": ["fruit"], "min_size": 64, "max_size": 96,
                                              "score_threshold": 0.7})
    return p, {k: v.clone() for k, v in m.net.state_dict().items()}


def test_coco_checkpoint_gets_a_two_class_head(tmp_path):
    torch.manual_seed(0)
    coco = build("resnet50_fpn", num_classes=91, min_size=64, max_size=96)
    sd = coco.state_dict()
    path = tmp_path / COCO_FILE
    torch.save(sd, path)  # the key layout of torchvision's COCO file, random values: nothing is downloaded
    m = FasterRCNN(weights=path, min_size=64, max_size=96)
    assert m.arch == "resnet50_fpn" and m.head_replaced
    pred = m.net.roi_heads.box_predictor
    assert pred.cls_score.out_features == 2 and pred.bbox_pred.out_features == 8
    got = m.net.state_dict()
    for k in ("backbone.body.layer1.0.conv1.weight", "backbone.fpn.layer_blocks.0.0.weight",
              "rpn.head.conv.0.0.weight", "roi_heads.box_head.fc7.weight"):
        assert torch.equal(got[k], sd[k]), k
    out = m.predict(np.zeros((72, 96, 3), np.uint8))
    assert all(i.class_name == "fruit" and i.score >= m.score_min for i in out)
    with pytest.raises(WeightsError, match="resnet50_fpn network, not the requested mobilenet"):
        FasterRCNN(weights=path, arch="mobilenet_v3_large_fpn")


def test_own_checkpoint_roundtrip(small_ckpt):
    path, sd = small_ckpt
    m = FasterRCNN(weights=path)
    assert m.arch == "mobilenet_v3_large_fpn" and not m.head_replaced
    assert m.score_threshold == 0.7 and m.net.transform.min_size == (64,)
    got = m.net.state_dict()
    k = "roi_heads.box_predictor.cls_score.weight"
    assert torch.allclose(got[k], sd[k], atol=1e-3) and not torch.equal(got[k], torch.zeros_like(got[k]))
    assert path.stat().st_size < 25e6  # fp16


def test_manifest_sha_and_class_checks(small_ckpt, weights_dir):
    src, _ = small_ckpt
    f = weights_dir / "small.pt"
    f.write_bytes(src.read_bytes())
    W.write_entry(entry("small", "small.pt", W.sha256(f)))
    m = get("faster-rcnn")  # the manifest default
    assert m.weights_path == str(f)
    get("faster-rcnn", weights="small")  # by manifest name
    W.write_entry(entry("small", "small.pt", W.sha256(f), classes=("fruit", "peduncle")))
    with pytest.raises(WeightsError, match=r"classes \['fruit', 'peduncle'\] differ"):
        get("faster-rcnn")
    W.write_entry(entry("small", "small.pt", W.sha256(f)))
    raw = bytearray(f.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    f.write_bytes(bytes(raw))
    with pytest.raises(WeightsError, match="sha256 .* differs from the manifest"):
        get("faster-rcnn")
    from tomatovision.models import info
    assert "sha256 mismatch" in info("faster-rcnn")["status"]


def test_corrupt_and_foreign_files(tmp_path, small_ckpt, weights_dir):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(WeightsError, match="cannot read the checkpoint"):
        get("faster-rcnn", weights=bad)
    other = tmp_path / "other.pt"
    sd, meta = torch.load(small_ckpt[0], weights_only=True)["state_dict"], {"classes": ["peduncle"]}
    W.save_checkpoint(other, sd, meta)
    with pytest.raises(WeightsError, match="classes"):
        get("faster-rcnn", weights=other)
    with pytest.raises(WeightsError, match="no shipped faster-rcnn weights"):
        get("faster-rcnn")  # empty manifest
    with pytest.raises(WeightsError, match="not found"):
        get("faster-rcnn", weights=tmp_path / "missing.pt")


def test_train_and_resume(tiny_dataset, tmp_path):
    from tomatovision.training.faster_rcnn import train

    ds = tiny_dataset()
    out = tmp_path / "run"
    p = train(ds.root, out, epochs=1, imgsz=64, batch=1, split="train", progress=False, seed=1)
    assert p.name == "model.pt" and (out / "last.pt").is_file()
    ck = torch.load(p, weights_only=True)
    assert ck["classes"] == ["fruit"] and ck["min_size"] == 64
    assert all(v.dtype == torch.float16 for v in ck["state_dict"].values() if v.is_floating_point())
    train(ds.root, out, epochs=2, imgsz=64, batch=1, split="train", progress=False, seed=1, resume=True)
    log = [json.loads(x) for x in (out / "train_log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log] == [1, 2]
    assert all(np.isfinite(r["loss"]) for r in log)
    m = FasterRCNN(weights=p)
    assert len(m.predict(ds.samples[0].frame)) <= 100


def test_box_masks():
    from tomatovision.instances import mask_bbox
    from tomatovision.models.faster_rcnn import detections_to_instances

    r = detections_to_instances(np.array([[10.0, 20.0, 30.0, 50.0]]), np.array([0.9]), (60, 80))
    (i,) = r.items
    assert i.bbox == (10.0, 20.0, 20.0, 30.0) and i.area == 600.0 and mask_bbox(i.mask) == i.bbox
    assert i.attributes["mask_from"] == "box" and i.score == pytest.approx(0.9)
    assert len(detections_to_instances(np.zeros((0, 4)), np.zeros(0), (60, 80))) == 0


def test_precise_bn_is_the_plain_average():
    from tomatovision.training.faster_rcnn import precise_bn

    m = FasterRCNN(untrained=True, min_size=64, max_size=96)
    net = m.net
    bn = net.backbone.body["0"][1]  # the first BatchNorm, after the stem convolution
    bn.running_mean.fill_(5.0)  # stale statistics
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 256, (72, 96, 3), dtype=np.uint8) for _ in range(3)]
    assert precise_bn(net, imgs, batch=2) > 40 and not net.training and bn.momentum == 0.01
    with torch.no_grad():
        x = [torch.from_numpy(i).permute(2, 0, 1).float() / 255 for i in imgs]
        feats = [net.backbone.body["0"][0](net.transform([xi])[0].tensors) for xi in x]
    per_image = [f.mean(dim=(0, 2, 3)) for f in feats]
    want = ((per_image[0] + per_image[1]) / 2 + per_image[2]) / 2  # an equal-weight average of the 2 batches
    assert torch.allclose(bn.running_mean, want, atol=1e-4)
