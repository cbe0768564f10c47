"""What the torchvision detectors (``faster-rcnn``, ``mask-rcnn``) share: loading a state dict, recording the
weights in use, and one forward pass on a frame."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..frame import RGBDFrame
from . import weights as W
from .base import Model, as_rgb


class TorchvisionModel(Model):
    """A torchvision detection network ``self.net`` of architecture ``self.arch``; ``family`` names it in errors."""

    family = "torchvision detector"

    def _start(self, weights, device: str | None, score_min: float, untrained: bool, hint: str):
        """Device, score floor and the checkpoint to load: (path, manifest entry), (None, None) when untrained;
        WeightsError saying how to get weights when there are none."""
        import torch

        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.score_min = score_min
        self.head_replaced = False
        path, entry = (None, None) if untrained else W.resolve(self.name, weights)
        if path is None and not untrained:
            raise W.WeightsError(f"no shipped {self.name} weights in {W.manifest_path()}: train them "
                                 f"({hint}) or pass weights=PATH")
        return path, entry

    def _read(self, path: Path, entry: dict | None, arch: str | None, read, infer, arch_name) -> tuple[dict, dict]:
        """(state dict, meta) of a verified checkpoint; sets ``self.arch`` to the architecture its keys show
        (``infer``) and refuses one other than the requested ``arch``."""
        W.verify(path, entry)
        sd, meta = read(path)
        found = infer(sd)
        if arch is not None and arch_name(arch) != found:
            raise W.WeightsError(f"{path}: holds a {found} network, not the requested {arch_name(arch)}")
        self.arch = found
        return sd, meta

    def _load(self, path: Path, sd: dict) -> None:
        try:
            self.net.load_state_dict(sd, strict=True)
        except RuntimeError as e:
            raise W.WeightsError(f"{path}: state dict does not fit a {self.arch} {self.family}: "
                                 f"{str(e).splitlines()[0]}") from None

    def _finish(self, path: Path | None, entry: dict | None, meta: dict, score_threshold: float | None) -> None:
        """Record the weights in use and the operating threshold (the manifest's, else the checkpoint's, else
        0.5 with a warning); put the network on its device in eval mode."""
        self.meta = meta
        self.weights_path = None if path is None else str(path)
        self.weights_sha256 = None if path is None else W.sha256(path)
        self.weights_entry = None if entry is None else entry["name"]
        self.score_threshold, self.threshold_source = W.operating_threshold(path, entry, meta, score_threshold)
        self.net.to(self.device).eval()

    def _forward(self, frame: RGBDFrame | np.ndarray) -> tuple[dict, tuple[int, int]]:
        """torchvision's output dict for one frame (boxes, labels, scores[, masks]) and the image size."""
        import torch

        rgb = as_rgb(frame)
        x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div_(255).to(self.device)
        self.net.eval()
        with torch.inference_mode():
            out = self.net([x])[0]
        return out, rgb.shape[:2]
