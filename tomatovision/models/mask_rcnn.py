"""``mask-rcnn``: torchvision Mask R-CNN instance segmentation (fruit / peduncle / main_stem by default).

Architectures: torchvision's ``maskrcnn_resnet50_fpn`` and ``maskrcnn_resnet50_fpn_v2`` (a user's checkpoint,
or torchvision's COCO files, whose 91-class box and mask predictors are replaced by fresh ones to fine-tune),
and ``mobilenet_v3_large_fpn``, the CPU variant on the backbone of ``faster-rcnn`` (its stride-16 / stride-32
FPN) with torchvision's mask head. Nothing is downloaded. A checkpoint names its classes (``meta["classes"]``,
in label order 1..N); a bare state dict of another class list needs ``classes=``
``"1=fruit,2=main_stem"`` names its labels by index; a checkpoint with its own names maps them,
``"tomato=fruit,stem=main_stem"``; ``-`` drops a class: :func:`~.base.map_classes`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..frame import RGBDFrame
from ..instances import CLASSES as ALL_CLASSES
from ..instances import Instance, Instances
from . import weights as W
from .base import ModelError, map_classes
from .torchvision_model import TorchvisionModel
from .faster_rcnn import DEFAULT_CONFIG, MOBILENET_FPN_CHANNELS, read_checkpoint, replace_head

CLASSES = ("fruit", "peduncle", "main_stem")
ARCHITECTURES = ("mobilenet_v3_large_fpn", "resnet50_fpn", "resnet50_fpn_v2")
COCO_NUM_CLASSES = 91
MASK_THRESHOLD = 0.5  # torchvision's mask logits -> probabilities; a pixel belongs where p >= 0.5


def arch_name(arch: str) -> str:
    a = arch.removeprefix("maskrcnn_")
    if a not in ARCHITECTURES:
        raise ModelError(f"unknown Mask R-CNN architecture {arch!r}; known: {list(ARCHITECTURES)}")
    return a


def build(arch: str = "mobilenet_v3_large_fpn", num_classes: int = len(CLASSES) + 1, score_min: float = 0.05,
          fpn_channels: int | None = None, **config):
    """A randomly initialised Mask R-CNN (no download)."""
    import torchvision.models.detection as D

    a = arch_name(arch)
    cfg = {**DEFAULT_CONFIG, **config, "box_score_thresh": score_min}
    if a == "resnet50_fpn":
        return D.maskrcnn_resnet50_fpn(weights=None, weights_backbone=None, num_classes=num_classes, **cfg)
    if a == "resnet50_fpn_v2":
        return D.maskrcnn_resnet50_fpn_v2(weights=None, weights_backbone=None, num_classes=num_classes, **cfg)
    from torchvision.models.detection import MaskRCNN as TVMaskRCNN
    from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
    from torchvision.ops import MultiScaleRoIAlign

    from .faster_rcnn import _mobilenet_model

    fr = _mobilenet_model(num_classes, int(fpn_channels or MOBILENET_FPN_CHANNELS), 256, **cfg)
    return TVMaskRCNN(fr.backbone, None, rpn_anchor_generator=fr.rpn.anchor_generator,
                      box_roi_pool=fr.roi_heads.box_roi_pool, box_head=fr.roi_heads.box_head,
                      box_predictor=fr.roi_heads.box_predictor,
                      mask_roi_pool=MultiScaleRoIAlign(["0", "1"], 14, 2),
                      mask_head=MaskRCNNHeads(fr.backbone.out_channels, (128, 128, 128, 128), 1),
                      mask_predictor=MaskRCNNPredictor(128, 128, num_classes), **cfg)


def infer_architecture(sd: dict) -> str:
    keys = sd.keys()
    if not any(k.startswith("roi_heads.mask_predictor.") for k in keys):
        raise ModelError("state dict has no mask predictor (roi_heads.mask_predictor.*): not a Mask R-CNN")
    if any(k.startswith("backbone.body.0.") for k in keys):
        return "mobilenet_v3_large_fpn"
    if "roi_heads.box_head.fc6.weight" in keys:
        return "resnet50_fpn"
    if any(k.startswith("roi_heads.box_head.0.") for k in keys):
        return "resnet50_fpn_v2"
    raise ModelError("state dict is neither torchvision's maskrcnn_resnet50_fpn(_v2) nor the MobileNetV3 variant")


class MaskRCNN(TorchvisionModel):
    """torchvision Mask R-CNN; ``predict`` returns instances with their predicted masks.

    ``weights``: None (the manifest's default, if any), a manifest name or a checkpoint path; ``classes``: the
    label names of a checkpoint that does not carry them (see the module doc); ``untrained=True`` builds a
    randomly initialised ``arch`` network (training from scratch starts here)."""

    name = "mask-rcnn"
    family = "Mask R-CNN"
    classes = CLASSES

    def __init__(self, weights: str | Path | None = None, arch: str | None = None, device: str | None = None,
                 score_threshold: float | None = None, score_min: float = 0.05, seed: int = 0,
                 untrained: bool = False, classes=None, **config):
        import torch

        path, entry = self._start(weights, device, score_min, untrained,
                                  "'tomatovision train mask-rcnn ...'; or a torchvision maskrcnn_resnet50_fpn(_v2) "
                                  "checkpoint")
        meta: dict = {}
        if path is None:
            self.arch = arch_name(arch or "mobilenet_v3_large_fpn")
            self.labels = {k: c for k, c in enumerate(CLASSES, start=1)}
            torch.manual_seed(seed)
            self.net = build(self.arch, num_classes=len(CLASSES) + 1, score_min=score_min, **config)
        else:
            sd, meta = self._read(path, entry, arch, read_checkpoint, infer_architecture, arch_name)
            n_cls = int(sd["roi_heads.box_predictor.cls_score.weight"].shape[0])
            cfg = {**{k: meta[k] for k in DEFAULT_CONFIG if k in meta}, **config}
            if self.arch == "mobilenet_v3_large_fpn":
                cfg["fpn_channels"] = int(sd["backbone.fpn.inner_blocks.0.0.weight"].shape[0])
            if n_cls == COCO_NUM_CLASSES and not meta and classes is None:  # torchvision's COCO file: fine-tune
                self.net = build(self.arch, num_classes=COCO_NUM_CLASSES, score_min=score_min, **cfg)
                self._load(path, sd)
                _replace_heads(self.net, len(CLASSES) + 1, seed)
                self.head_replaced = True
                self.labels = {k: c for k, c in enumerate(CLASSES, start=1)}
            else:
                own = meta.get("classes") or (entry or {}).get("classes")
                if own is not None and len(own) != n_cls - 1:
                    raise W.WeightsError(f"{path}: records {len(own)} classes {own} but its predictor has "
                                         f"{n_cls - 1} (+ background)")
                names = {k: str(n) for k, n in enumerate(own, start=1)} if own else \
                    {k: str(k) for k in range(1, n_cls)}
                try:
                    self.labels = map_classes(names, classes, str(path))
                except ModelError as e:
                    raise W.WeightsError(str(e) + ("" if own else " (a bare state dict: name its labels by "
                                                   "index, e.g. classes='1=fruit,2=main_stem')")) from None
                self.net = build(self.arch, num_classes=n_cls, score_min=score_min, **cfg)
                self._load(path, sd)
        self.classes = tuple(c for c in ALL_CLASSES if c in set(self.labels.values()))
        self._finish(path, entry, meta, score_threshold)

    def predict(self, frame: RGBDFrame | np.ndarray) -> Instances:
        """Instances scoring >= ``score_min`` with masks where the mask probability >= 0.5, best first."""
        out, (h, w) = self._forward(frame)
        res = Instances(image_size=(h, w))
        masks = (out["masks"][:, 0] >= MASK_THRESHOLD).cpu().numpy() if len(out["boxes"]) else np.zeros((0, h, w))
        for box, label, score, m in zip(out["boxes"].cpu().numpy(), out["labels"].cpu().numpy(),
                                        out["scores"].cpu().numpy(), masks):
            cls = self.labels.get(int(label))
            if cls is None or not m.any():
                continue
            inst = Instance.from_mask(cls, np.asfortranarray(m), score=float(score))
            res.append(inst)
        return res

    def describe(self) -> dict:
        return {**super().describe(), "architecture": f"maskrcnn_{self.arch}",
                "labels": {str(k): v for k, v in self.labels.items()}}


def _replace_heads(net, num_classes: int, seed: int) -> None:
    """Fresh box and mask predictors for ``num_classes`` (seeded), as when fine-tuning COCO weights."""
    import torch
    from torchvision.models.detection.mask_rcnn import MaskRCNNPredictor

    replace_head(net, num_classes, seed)
    mp = net.roi_heads.mask_predictor
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed + 1)
        net.roi_heads.mask_predictor = MaskRCNNPredictor(mp.conv5_mask.in_channels, mp.conv5_mask.out_channels,
                                                         num_classes)


__all__ = ["MaskRCNN", "build", "infer_architecture"]
