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


def map_classes(names: dict[int, str], spec=None, where: str = "checkpoint") -> dict[int, str]:
    """{label index: our class} for a network whose labels are ``names`` ({index: its class name}).

    ``spec`` None: every name must be one of ours (tomatovision.instances.CLASSES). Otherwise
    ``"tomato=fruit,stem=main_stem,leaf=-"`` (or a dict): keys are the network's class names or label indices,
    values ours or ``-`` (dropped); labels not named are dropped too.
    """
    from ..instances import CLASSES as OURS

    if spec is None:
        bad = [n for n in names.values() if n not in OURS]
        if bad:
            raise ModelError(f"{where}: classes {sorted(names.values())} are not ours {list(OURS)}: pass a class "
                             f"map, e.g. classes='{bad[0]}=fruit'")
        return dict(names)
    if isinstance(spec, str):
        pairs = [p.split("=", 1) for p in spec.split(",") if p.strip()]
        if any(len(p) != 2 for p in pairs):
            raise ModelError(f"{where}: class map {spec!r} must be NAME=CLASS pairs, e.g. tomato=fruit,stem=main_stem")
        spec = {k.strip(): v.strip() for k, v in pairs}
    by_name = {n: k for k, n in names.items()}
    out = {}
    for k, v in spec.items():
        k = str(k)
        idx = by_name.get(k, int(k) if k.lstrip("-").isdigit() else None)
        if idx not in names:
            raise ModelError(f"{where}: class map names {k!r}, which is not a class of the network "
                             f"{[names[i] for i in sorted(names)]}")
        if v != "-" and v not in OURS:
            raise ModelError(f"{where}: class map sends {k!r} to {v!r}, not one of ours {list(OURS)} (or '-')")
        if v != "-":
            out[idx] = v
    if not out:
        raise ModelError(f"{where}: the class map {spec} keeps no class")
    return out
