"""``stem-seg``: peduncles and main stems segmented at the camera's full resolution by a small U-Net on RGB-D.

Peduncles are a few pixels wide (median 79 px of area on tomato-synth-v1): a detector that resizes the frame
(yolo-seg at 320-480 px) loses them. This network never resizes: a 4-level U-Net (torch blocks, ~0.5 M
parameters) labels every pixel background / peduncle / main stem from RGB and metric depth; instances are the
8-connected components of each class (area >= ``min_area``), scored by their mean class probability.
"""
from __future__ import annotations

import numpy as np

from ..frame import RGBDFrame
from ..instances import Instance, Instances, encode_mask
from .base import Model, ModelError

CLASSES = ("peduncle", "main_stem")  # the instances it returns: network outputs 1 and 2 (0 is background)
FRUIT = "fruit"  # an optional last output: fruit pixels (two-stage refines a detector's box masks with them)
DEPTH_MAX_M = 1.5


def inputs(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(4, H, W) float32 network input: RGB in [0, 1] and depth / 1.5 m clipped to [0, 1] (0 = no depth)."""
    x = np.empty((4, *rgb.shape[:2]), np.float32)
    x[:3] = np.moveaxis(rgb, -1, 0) / np.float32(255)
    x[3] = np.clip(np.nan_to_num(depth, nan=0.0) / DEPTH_MAX_M, 0, 1)
    return x


def build_net(width: int = 16, fruit: bool = False, fruit_instances: bool = False, levels: int = 4):
    """The U-Net (:mod:`.stem_seg_net`; torch is imported only here); ``fruit`` adds the fruit output,
    ``fruit_instances`` two (fruit edge and fruit core, :mod:`.unet_seg`)."""
    from .stem_seg_net import UNet

    return UNet(width, 1 + len(CLASSES) + (2 if fruit_instances else int(fruit)), levels=levels)


def instances_from_probs(prob: np.ndarray, min_area: int = 8, threshold: float = 0.5,
                         label: np.ndarray | None = None) -> Instances:
    """Instances of each class from (1 + len(CLASSES) [+ 1], H, W) probabilities: the 8-connected components of the
    pixels whose most likely class it is (and with probability >= ``threshold``), scored by their mean
    probability."""
    import cv2

    h, w = prob.shape[1:]
    label = prob.argmax(0) if label is None else label  # the caller's, when it has it
    out = Instances(image_size=(h, w))
    for k, name in enumerate(CLASSES, start=1):
        sel = ((label == k) & (prob[k] >= threshold)).astype(np.uint8)
        n, comp, stats, _ = cv2.connectedComponentsWithStats(sel, connectivity=8)
        for j in range(1, n):
            if stats[j, cv2.CC_STAT_AREA] < min_area:
                continue
            m = comp == j
            x, y, bw, bh = (int(v) for v in stats[j, :4])
            out.append(Instance(name, encode_mask(m), (float(x), float(y), float(bw), float(bh)),
                                float(prob[k][m].mean())))
    return out


class StemSeg(Model):
    """Peduncle and main-stem instances from the full-resolution U-Net (module doc)."""

    name = "stem-seg"
    classes = CLASSES
    score_threshold = 0.5
    requires_fruit_instances = False
    train_hint = "tomatovision train stem-seg"

    def __init__(self, weights=None, device: str = "cpu", min_area: int = 8, score_threshold: float | None = None):
        from . import weights as w

        path, entry = w.resolve(self.name, weights)
        if path is None:
            raise ModelError(f"{self.name} has no shipped weights: train them with '{self.train_hint}' "
                             "(or 'make weights'), or pass weights=PATH")
        w.verify(path, entry)
        ckpt = w.load_torch(path)
        if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
            raise ModelError(f"{path}: not a {self.name} checkpoint (no state_dict)")
        w.check_classes(path, ckpt.get("classes", CLASSES), CLASSES)
        self.has_fruit = bool(ckpt.get("fruit_output", False))
        self.fruit_instances = bool(ckpt.get("fruit_instances", False))
        if self.requires_fruit_instances and not self.fruit_instances:
            raise ModelError(f"{path}: a stem-seg checkpoint without fruit instances (train with "
                             f"'tomatovision train stem-seg --fruit-instances')")
        self.net = build_net(int(ckpt.get("width", 16)), self.has_fruit, self.fruit_instances,
                             int(ckpt.get("levels", 4)))
        try:
            self.net.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()})
        except RuntimeError as e:
            raise ModelError(f"{path}: state_dict does not fit the {self.name} network: {e}") from None
        self.net.eval().to(device)
        self.meta = {k: v for k, v in ckpt.items() if k != "state_dict"}  # the training record (publish reads it)
        self.device, self.min_area = device, int(min_area)
        self.weights_path, self.weights_entry = str(path), (entry or {}).get("name")
        self.weights_sha256 = w.sha256(path)
        self.score_threshold, self.threshold_source = w.operating_threshold(path, entry, ckpt, score_threshold)

    def probabilities(self, frame: RGBDFrame) -> np.ndarray:
        """(3 to 5, H, W) class probabilities: background, peduncle, main stem [, fruit | fruit edge, core]
        (padded to a multiple of 2^(levels - 1) and cropped back)."""
        import torch

        x = inputs(frame.rgb, frame.depth)
        h, w = x.shape[1:]
        m = 2 ** (getattr(self.net, "levels", 4) - 1)
        ph, pw = (-h) % m, (-w) % m
        if ph or pw:
            x = np.pad(x, ((0, 0), (0, ph), (0, pw)), mode="edge")
        with torch.inference_mode():
            p = torch.softmax(self.net(torch.from_numpy(x)[None].to(self.device)), 1)[0].cpu().numpy()
        return p[:, :h, :w]

    def predict(self, frame: RGBDFrame) -> Instances:
        return self.predict_with_fruit(frame)[0]

    def predict_with_fruit(self, frame: RGBDFrame) -> tuple[Instances, np.ndarray | None]:
        """The instances and the (H, W) bool fruit-pixel map (None without the fruit output), from one pass."""
        if not isinstance(frame, RGBDFrame):
            raise ValueError(f"{self.name} needs an RGBDFrame (it reads depth)")
        p = self.probabilities(frame)
        label = p.argmax(0)
        fruit = (label > len(CLASSES)) if self.has_fruit else None
        return instances_from_probs(p, self.min_area, label=label), fruit
