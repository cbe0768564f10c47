"""``faster-rcnn``: torchvision Faster R-CNN with two classes, tomato (= ``fruit``) and background
(soft-gripper-faster-rcnn-sphere-fit.txt, section III.A).

``mobilenet_v3_large_fpn`` is the CPU default (MobileNetV3-Large with an FPN on its stride-16 and stride-32
stages, see ``MOBILENET_RETURN``); ``resnet50_fpn`` is the paper's network (torchvision's builder). Nothing is ever
downloaded (``weights=None, weights_backbone=None``): a model is trained here or loaded from a checkpoint,
including torchvision's COCO file ``fasterrcnn_resnet50_fpn_coco-258fb6c6.pth``, whose 91-class box
predictor is replaced by a freshly initialised two-class one, as the paper did before fine-tuning.
A detector has no mask: each instance's mask is its filled box (``attributes["mask_from"] = "box"``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..frame import RGBDFrame
from ..instances import Instance, Instances, stored_rle
from . import weights as W
from .base import ModelError
from .torchvision_model import TorchvisionModel

CLASSES = ("fruit",)
ARCHITECTURES = {"mobilenet_v3_large_fpn": "fasterrcnn_mobilenet_v3_large_fpn",
                 "resnet50_fpn": "fasterrcnn_resnet50_fpn",
                 "efficientnet_lite0_fpn": "fasterrcnn_efficientnet_lite0_fpn"}
COCO_NUM_CLASSES = 91
# Hyper-parameters that change the network's behaviour (kept in every checkpoint's meta); the RoI and
# proposal counts are below torchvision's defaults because an image holds ~5 fruits and the CPU is slow.
DEFAULT_CONFIG = dict(min_size=416, max_size=1333, box_batch_size_per_image=128, rpn_pre_nms_top_n_train=1200,
                      rpn_post_nms_top_n_train=600, rpn_pre_nms_top_n_test=600, rpn_post_nms_top_n_test=300,
                      box_detections_per_img=100)


def arch_name(arch: str) -> str:
    """Short architecture name (``mobilenet_v3_large_fpn`` | ``resnet50_fpn``); accepts torchvision's names."""
    a = arch.removeprefix("fasterrcnn_")
    if a not in ARCHITECTURES:
        raise ModelError(f"unknown Faster R-CNN architecture {arch!r}; known: {sorted(ARCHITECTURES)}")
    return a


# Width of the two-layer box head: torchvision's 1024 for resnet50_fpn (COCO-compatible); 256 for the CPU
# variant, whose 1024-wide head alone (12.8 M parameters) would make its fp16 checkpoint exceed 25 MB.
BOX_HEAD_DIM = {"resnet50_fpn": 1024, "mobilenet_v3_large_fpn": 256, "efficientnet_lite0_fpn": 256}
# The CPU variant's FPN: MobileNetV3-Large's stride-16 (features[12], 112 ch) and stride-32 (features[16],
# 960 ch) outputs + a max-pool level, 128 channels, anchors 16..256 px. torchvision's own builder feeds the
# FPN two stride-32 maps only: a 20-px fruit then falls inside one feature cell, and a from-scratch box head
# learns nothing (its scores stay constant). State dicts of torchvision's builder do not load into it.
MOBILENET_RETURN = {"12": "0", "16": "1"}
MOBILENET_IN_CHANNELS = [112, 960]
MOBILENET_FPN_CHANNELS = 128
MOBILENET_ANCHORS = (16, 32, 64, 128, 256)


def _mobilenet_model(num_classes: int, fpn_channels: int, dim: int, **cfg):
    from torchvision.models import mobilenet_v3_large
    from torchvision.models.detection import FasterRCNN as TVFasterRCNN
    from torchvision.models.detection.anchor_utils import AnchorGenerator
    from torchvision.models.detection.backbone_utils import BackboneWithFPN
    from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
    from torchvision.ops import MultiScaleRoIAlign
    from torchvision.ops.feature_pyramid_network import LastLevelMaxPool

    feats = mobilenet_v3_large(weights=None).features
    backbone = BackboneWithFPN(feats, MOBILENET_RETURN, MOBILENET_IN_CHANNELS, fpn_channels,
                               extra_blocks=LastLevelMaxPool())
    anchors = AnchorGenerator((MOBILENET_ANCHORS,) * 3, ((0.5, 1.0, 2.0),) * 3)
    return TVFasterRCNN(backbone, None, rpn_anchor_generator=anchors,
                        box_roi_pool=MultiScaleRoIAlign(["0", "1", "pool"], 7, 2),
                        box_head=TwoMLPHead(fpn_channels * 49, dim), box_predictor=FastRCNNPredictor(dim, num_classes),
                        **cfg)


# The pretrained variant (issue 21): ImageNet EfficientNet-Lite0 (models/backbones.py) with an FPN on its
# stride-8 / 16 / 32 maps + a max-pool level (stride 64), two anchor sizes per level from 16 px (a 20-px fruit
# at stride 8 spans 2-3 cells) to 192 px, with regression reaching 300+ px.
LITE_ANCHORS = ((16, 24), (32, 48), (64, 96), (128, 192))


def _efficientnet_model(num_classes: int, fpn_channels: int, dim: int, pretrained: bool = True, **cfg):
    from torchvision.models.detection import FasterRCNN as TVFasterRCNN
    from torchvision.models.detection.anchor_utils import AnchorGenerator
    from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
    from torchvision.ops import MultiScaleRoIAlign

    from .backbones import RETURN, BodyWithFPN, efficientnet_body

    backbone = BodyWithFPN(efficientnet_body("lite0", pretrained), RETURN["lite0"][1], fpn_channels)
    anchors = AnchorGenerator(LITE_ANCHORS, ((0.5, 1.0, 2.0),) * len(LITE_ANCHORS))
    return TVFasterRCNN(backbone, None, rpn_anchor_generator=anchors,
                        box_roi_pool=MultiScaleRoIAlign(["0", "1", "2"], 7, 2),
                        box_head=TwoMLPHead(fpn_channels * 49, dim), box_predictor=FastRCNNPredictor(dim, num_classes),
                        **cfg)


def build(arch: str = "mobilenet_v3_large_fpn", num_classes: int = len(CLASSES) + 1, score_min: float = 0.05,
          box_head_dim: int | None = None, fpn_channels: int | None = None, pretrained: bool = True, **config):
    """A randomly initialised Faster R-CNN (no download: no weights, no backbone weights): torchvision's
    ``fasterrcnn_resnet50_fpn`` (box head ``box_head_dim`` wide, default 1024), or the CPU variant on
    MobileNetV3-Large described at ``MOBILENET_RETURN``."""
    import torchvision.models.detection as D
    from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead

    a = arch_name(arch)
    cfg = {**DEFAULT_CONFIG, **config, "box_score_thresh": score_min}
    dim = int(box_head_dim or BOX_HEAD_DIM[a])
    if a == "mobilenet_v3_large_fpn":
        return _mobilenet_model(num_classes, int(fpn_channels or MOBILENET_FPN_CHANNELS), dim, **cfg)
    if a == "efficientnet_lite0_fpn":  # ImageNet weights for a new network; a checkpoint overwrites them
        return _efficientnet_model(num_classes, int(fpn_channels or MOBILENET_FPN_CHANNELS), dim, pretrained, **cfg)
    model = D.fasterrcnn_resnet50_fpn(weights=None, weights_backbone=None, num_classes=num_classes, **cfg)
    if dim != model.roi_heads.box_head.fc7.out_features:
        model.roi_heads.box_head = TwoMLPHead(model.backbone.out_channels * 49, dim)
        model.roi_heads.box_predictor = FastRCNNPredictor(dim, num_classes)
    return model


def infer_architecture(state_dict: dict) -> str:
    """``resnet50_fpn`` or ``mobilenet_v3_large_fpn`` from a state dict's backbone key layout."""
    keys = state_dict.keys()
    if any(k.startswith("backbone.body.layer1.") for k in keys):
        return "resnet50_fpn"
    if any(k.startswith("backbone.body.0.") for k in keys):
        return "mobilenet_v3_large_fpn"
    if any(k.startswith("backbone.body.blocks.") for k in keys):
        return "efficientnet_lite0_fpn"
    raise ModelError("state dict has neither a ResNet-50 nor a MobileNetV3 backbone (backbone.body.*)")


def replace_head(model, num_classes: int = len(CLASSES) + 1, seed: int = 0) -> None:
    """Swap the box predictor for a freshly initialised ``num_classes`` one (seeded), as for COCO weights."""
    import torch
    from torchvision.models.detection.faster_rcnn import FastRCNNPredictor

    in_features = model.roi_heads.box_predictor.cls_score.in_features
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model.roi_heads.box_predictor = FastRCNNPredictor(in_features, num_classes)


def read_checkpoint(path: Path) -> tuple[dict, dict]:
    """(state_dict, meta) of a tomatovision checkpoint, a training ``last.pt`` or a bare torchvision state dict."""
    obj = W.load_torch(path)
    if isinstance(obj, dict) and obj.get("format") == W.CHECKPOINT_FORMAT:
        return obj["state_dict"], {k: v for k, v in obj.items() if k != "state_dict"}
    if isinstance(obj, dict) and isinstance(obj.get("model"), dict) and "meta" in obj:
        return obj["model"], dict(obj["meta"])
    if isinstance(obj, dict) and obj and all(hasattr(v, "shape") for v in obj.values()):
        return obj, {}
    raise W.WeightsError(f"{path}: not a Faster R-CNN checkpoint (expected a state dict or a tomatovision "
                         f"checkpoint)")


def _dim(sd: dict, key: str, path: Path) -> int:
    if key not in sd:
        raise W.WeightsError(f"{path}: state dict has no {key!r}: not a Faster R-CNN checkpoint")
    return int(sd[key].shape[0])


class FasterRCNN(TorchvisionModel):
    """Faster R-CNN fruit detector; ``predict`` returns ``fruit`` instances with box-shaped masks.

    ``weights``: None (the manifest's default), a manifest name or a checkpoint path; ``untrained=True``
    builds a randomly initialised ``arch`` network instead (the start of training from scratch)."""

    name = "faster-rcnn"
    family = "Faster R-CNN"
    classes = CLASSES

    def __init__(self, weights: str | Path | None = None, arch: str | None = None, device: str | None = None,
                 score_threshold: float | None = None, score_min: float = 0.05, seed: int = 0,
                 untrained: bool = False, **config):
        import torch

        path, entry = self._start(weights, device, score_min, untrained,
                                  "'make weights' or 'tomatovision train faster-rcnn ...'")
        meta: dict = {}
        if path is None:  # randomly initialised network (training from scratch starts here)
            self.arch = arch_name(arch or "mobilenet_v3_large_fpn")
            torch.manual_seed(seed)
            self.net = build(self.arch, score_min=score_min, **config)
        else:
            sd, meta = self._read(path, entry, arch, read_checkpoint, infer_architecture, arch_name)
            n_cls = _dim(sd, "roi_heads.box_predictor.cls_score.weight", path)
            if "classes" in meta:
                W.check_classes(path, meta["classes"], CLASSES)
            if entry is not None:
                W.check_classes(path, entry["classes"], CLASSES)
            cfg = {**{k: meta[k] for k in DEFAULT_CONFIG if k in meta}, **config}
            cfg["box_head_dim"] = _dim(sd, "roi_heads.box_head.fc7.weight", path)
            if self.arch in ("mobilenet_v3_large_fpn", "efficientnet_lite0_fpn"):
                cfg["fpn_channels"] = _dim(sd, "backbone.fpn.inner_blocks.0.0.weight", path)
            if self.arch == "efficientnet_lite0_fpn":
                cfg["pretrained"] = False  # the checkpoint holds every weight
            if n_cls == COCO_NUM_CLASSES and not meta:
                self.net = build(self.arch, num_classes=COCO_NUM_CLASSES, score_min=score_min, **cfg)
                self._load(path, sd)
                replace_head(self.net, seed=seed)
                self.head_replaced = True
            elif n_cls == len(CLASSES) + 1:
                self.net = build(self.arch, score_min=score_min, **cfg)
                self._load(path, sd)
            else:
                raise W.WeightsError(f"{path}: box predictor has {n_cls} classes; expected {len(CLASSES) + 1} "
                                     f"(background + {list(CLASSES)}) or COCO's {COCO_NUM_CLASSES}")
        self._finish(path, entry, meta, score_threshold)

    def predict(self, frame: RGBDFrame | np.ndarray) -> Instances:
        """Fruit boxes scoring >= ``score_min``, best first."""
        out, size = self._forward(frame)
        return detections_to_instances(out["boxes"].cpu().numpy(), out["scores"].cpu().numpy(), size)


def detections_to_instances(boxes_xyxy: np.ndarray, scores: np.ndarray, size: tuple[int, int]) -> Instances:
    """xyxy boxes (pixel edges) and scores to ``fruit`` Instances whose masks are the filled boxes
    (RLE straight from the box, ``maskUtils.frPyObjects``)."""
    from pycocotools import mask as mask_utils

    h, w = size
    out = Instances(image_size=(h, w))
    if len(boxes_xyxy) == 0:
        return out
    b = np.asarray(boxes_xyxy, np.float64).reshape(-1, 4)
    xywh = np.stack([b[:, 0], b[:, 1], b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]], axis=1)
    for box, rle, s in zip(xywh, mask_utils.frPyObjects(xywh, h, w), scores):
        rle = stored_rle(rle)
        out.append(Instance("fruit", rle, tuple(float(x) for x in box), float(s), attributes={"mask_from": "box"}))
    return out
