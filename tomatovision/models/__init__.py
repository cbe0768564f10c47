"""Model zoo: ``get(name, weights=None, **kw) -> Model`` with ``Model.predict(frame) -> Instances``.

Registered: ``cr-threshold`` (colour threshold, no weights), ``yolo-seg`` (ultralytics YOLOv8-seg, optional
extra), ``faster-rcnn`` and ``mask-rcnn`` (torchvision), ``stem-seg`` (peduncles and main stems at full
resolution, a small U-Net on RGB-D) and ``two-stage`` (faster-rcnn's fruits with stem-seg's parts), ``unet-seg`` (all three from stem-seg's network
with fruit edge / core outputs). ``available()`` lists the names, ``info(name)`` says each one's
classes, weights and status.
"""
from __future__ import annotations

import importlib
from pathlib import Path

from . import weights as weights_mod
from .base import Model, ModelError
from .weights import WeightsError

# name -> (module, class, classes, needs weights)
_REGISTRY: dict[str, tuple[str, str, tuple[str, ...], bool]] = {
    "cr-threshold": ("tomatovision.models.cr_threshold", "CrThreshold", ("fruit",), False),
    "faster-rcnn": ("tomatovision.models.faster_rcnn", "FasterRCNN", ("fruit",), True),
    "mask-rcnn": ("tomatovision.models.mask_rcnn", "MaskRCNN", ("fruit", "peduncle", "main_stem"), True),
    "yolo-seg": ("tomatovision.models.yolo_seg", "YoloSeg", ("fruit", "peduncle", "main_stem"), True),
    "stem-seg": ("tomatovision.models.stem_seg", "StemSeg", ("peduncle", "main_stem"), True),
    "two-stage": ("tomatovision.models.two_stage", "TwoStage", ("fruit", "peduncle", "main_stem"), True),
    "unet-seg": ("tomatovision.models.unet_seg", "UNetSeg", ("fruit", "peduncle", "main_stem"), True),
}
_COMPOSED = {"two-stage": ("faster-rcnn", "stem-seg")}  # ready when each part is
_MAKE_TARGET = {"faster-rcnn": "make weights", "stem-seg": "make weights", "unet-seg": "make weights",
                "yolo-seg": "make weights-yolo"}  # the Makefile target that retrains a model's shipped weights


def train_hint(name: str) -> str:
    """How to get weights for ``name``: its make target where one trains it, else train and publish them."""
    own = (f"'tomatovision train {name} --data DIR|CARD --out RUN', then 'tomatovision models publish {name} "
           f"RUN/model.pt --name NAME'")
    if name in _MAKE_TARGET:
        return f"run '{_MAKE_TARGET[name]}', or {own}"
    return f"no make target trains {name}: run {own}"


def available() -> list[str]:
    """Registered model names, sorted."""
    return sorted(_REGISTRY)


def _entry(name: str):
    if name not in _REGISTRY:
        raise ModelError(f"unknown model {name!r}; available: {available()}")
    return _REGISTRY[name]


def model_class(name: str) -> type[Model]:
    mod, cls, _, _ = _entry(name)
    return getattr(importlib.import_module(mod), cls)


def get(name: str, weights: str | Path | None = None, **kw) -> Model:
    """The model ``name`` with ``weights`` (None: its default shipped checkpoint, a manifest name or a path)."""
    return model_class(name)(weights=weights, **kw)


def info(name: str) -> dict:
    """``{name, classes, weights, status}``: status is ``ready``, or says what is missing and how to fix it."""
    mod, _, classes, needs_weights = _entry(name)
    out = {"name": name, "classes": list(classes), "weights": None, "status": "ready"}
    if name in _COMPOSED:
        parts = [info(p) for p in _COMPOSED[name]]
        out["weights"] = " + ".join(str(p["weights"]) for p in parts)
        bad = [f"{p['name']}: {p['status']}" for p in parts if p["status"] != "ready"]
        out["status"] = bad[0] if bad else "ready"
        return out
    if name == "yolo-seg":
        from .yolo_seg import INSTALL_HINT, ultralytics_available

        if not ultralytics_available():
            out["status"] = f"not installed: {INSTALL_HINT}"
    if not needs_weights:
        out["weights"] = "none (no learning)"
        return out
    try:
        e = weights_mod.default_entry(name)
    except WeightsError as err:
        out["weights"], out["status"] = None, f"bad manifest: {err}"
        return out
    if e is None:
        out["weights"] = None
        if out["status"] == "ready":
            out["status"] = f"no shipped weights: {train_hint(name)}"
        return out
    out["weights"] = e["file"]
    path = weights_mod.weights_dir() / e["file"]
    if not path.is_file():
        out["status"] = f"weights file missing: {path} ({weights_mod.restore_hint()})"
    elif weights_mod.sha256(path) != e["sha256"]:
        out["status"] = f"weights sha256 mismatch: {path} (corrupt or replaced; {weights_mod.restore_hint()})"
    return out


__all__ = ["Model", "ModelError", "WeightsError", "available", "get", "info", "model_class"]
