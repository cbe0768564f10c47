"""The model interface: ``Model.predict(frame) -> Instances`` (class, mask, box, score)."""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from ..frame import RGBDFrame
from ..instances import Instances


class ModelError(RuntimeError):
    """A model cannot be built or loaded (missing optional dependency, bad weights, class mismatch)."""


def as_rgb(frame: RGBDFrame | np.ndarray) -> np.ndarray:
    """The uint8 (H, W, 3) RGB image of a frame (or the array itself); ValueError otherwise."""
    rgb = frame.rgb if isinstance(frame, RGBDFrame) else np.asarray(frame)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected a uint8 (H, W, 3) RGB image, got {rgb.dtype} {rgb.shape}")
    return rgb


class Model(ABC):
    """A perception model. ``predict`` returns every instance scoring at least ``score_min``; the
    operating threshold ``score_threshold`` is where precision / recall are reported."""

    name: ClassVar[str] = ""
    classes: tuple[str, ...] = ()
    score_threshold: float = 0.5
    score_min: float = 0.05

    @abstractmethod
    def predict(self, frame: RGBDFrame | np.ndarray) -> Instances:
        """Instances (class_name, RLE mask, xywh box, score) found in one frame."""

    def describe(self) -> dict:
        """Name, classes and the weights in use (for ``tomatovision models list`` and metrics.json)."""
        return {"name": self.name, "classes": list(self.classes), "weights": getattr(self, "weights_path", None),
                "weights_sha256": getattr(self, "weights_sha256", None),
                "weights_entry": getattr(self, "weights_entry", None), "score_threshold": self.score_threshold,
                "score_threshold_source": getattr(self, "threshold_source", "model default")}
