"""``yolo-seg``: ultralytics YOLOv8-seg (n size by default) with classes fruit / peduncle / main_stem
(approach-direction-ellipse-yolov8.txt).

ultralytics is AGPL-3.0, so it is the optional extra ``tomatovision[yolo]``, installed without its
dependencies (it requires opencv-python, which clashes with opencv-python-headless): ``make yolo``, i.e.
``pip install -e '.[yolo]'`` (its other requirements) then ``pip install --no-deps ultralytics==8.4.190``.
``configure_offline`` runs before ultralytics is imported: no network attempt, no auto-install, settings
in the project's ``.cache/ultralytics`` with ``sync=False`` and a local ``Arial.ttf`` (matplotlib's
DejaVuSans) so that plotting never downloads a font.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from ..frame import RGBDFrame
from ..instances import CLASSES as ALL_CLASSES
from ..instances import Instance, Instances
from ..paths import cache_root, checkout
from . import weights as W
from .base import Model, ModelError, as_rgb, map_classes

CLASSES = ("fruit", "peduncle", "main_stem")
SIZES = ("n", "s", "m", "l", "x")
INSTALL_HINT = ("yolo-seg needs the optional extra tomatovision[yolo] (ultralytics, AGPL-3.0): " + (
    "run 'make yolo', or \".venv/bin/pip install -e '.[yolo]' && .venv/bin/pip install --no-deps ultralytics==8.4.190\" "
    if checkout() is not None else
    "\"pip install 'tomatovision[yolo]' && pip install --no-deps ultralytics==8.4.190\" ") +
    "(--no-deps keeps opencv-python-headless the only OpenCV)")
FONTS = ("Arial.ttf", "Arial.Unicode.ttf")


def config_dir() -> Path:
    """$YOLO_CONFIG_DIR, or <checkout>/.cache/ultralytics (the user's cache for an installed wheel)."""
    return Path(os.environ.get("YOLO_CONFIG_DIR") or cache_root() / "ultralytics")


def configure_offline() -> Path:
    """Set YOLO_OFFLINE=1, YOLO_AUTOINSTALL=0 and YOLO_CONFIG_DIR (before ultralytics is imported), set
    ``sync=False``, and put the fonts ultralytics would download (Arial.ttf, Arial.Unicode.ttf: copies of
    matplotlib's DejaVuSans) into that folder and ultralytics' settings folder in it. Returns the folder."""
    import sys

    d = config_dir()
    d.mkdir(parents=True, exist_ok=True)
    if "ultralytics" not in sys.modules:
        os.environ["YOLO_OFFLINE"] = "1"
        os.environ["YOLO_AUTOINSTALL"] = "0"
        os.environ["YOLO_CONFIG_DIR"] = str(d)
    import matplotlib

    src = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
    targets = [d]
    if ultralytics_available():
        from ultralytics import settings
        from ultralytics.utils import USER_CONFIG_DIR  # <config dir>/Ultralytics in ultralytics 8.4

        targets.append(Path(USER_CONFIG_DIR))
        if settings.get("sync", True):
            settings.update(sync=False)
    for t in targets:
        t.mkdir(parents=True, exist_ok=True)
        for name in FONTS:
            if not (t / name).is_file():
                shutil.copyfile(src, t / name)
    return d


def ultralytics_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("ultralytics") is not None


def require_ultralytics():
    """Import ultralytics offline; ModelError with the install command when it is missing."""
    if not ultralytics_available():
        raise ModelError(INSTALL_HINT)
    configure_offline()
    import ultralytics

    return ultralytics


def new_yolo(size: str = "n", classes=CLASSES):
    """A randomly initialised YOLOv8-seg of the given size with ``classes`` (built from ultralytics' yaml)."""
    require_ultralytics()
    from ultralytics import YOLO
    from ultralytics.nn.tasks import SegmentationModel, yaml_model_load

    if size not in SIZES:
        raise ModelError(f"unknown YOLOv8 size {size!r}; known: {SIZES}")
    cfg = yaml_model_load(f"yolov8{size}-seg.yaml")
    cfg["nc"] = len(classes)
    y = YOLO(f"yolov8{size}-seg.yaml", task="segment")
    y.model = SegmentationModel(cfg, nc=len(classes), verbose=False)
    y.model.names = dict(enumerate(classes))
    y.model.args = {"task": "segment"}
    return y


class YoloSeg(Model):
    """YOLOv8-seg instance segmentation of fruit, peduncle and main stem."""

    name = "yolo-seg"
    classes = CLASSES

    def __init__(self, weights: str | Path | None = None, size: str = "n", imgsz: int | None = None,
                 device: str | None = None, score_threshold: float | None = None, score_min: float = 0.05,
                 untrained: bool = False, classes=None):
        require_ultralytics()
        from ultralytics import YOLO

        import torch

        self.device = device or ("cuda:0" if torch.cuda.is_available() else "cpu")
        self.score_min = score_min
        path, entry = (None, None) if untrained else W.resolve(self.name, weights)
        if path is None and not untrained:
            raise W.WeightsError(f"no shipped yolo-seg weights in {W.manifest_path()}: train them "
                                 f"('tomatovision train yolo-seg ...') or pass weights=PATH")
        self.labels = dict(enumerate(CLASSES))
        if path is None:
            self.yolo, self.size = new_yolo(size), size
            self.imgsz = imgsz or 416
        else:
            W.verify(path, entry)
            try:
                self.yolo = YOLO(str(path), task="segment")
            except Exception as e:  # ultralytics raises many kinds for a bad file
                raise W.WeightsError(f"{path}: cannot load the YOLO checkpoint: {type(e).__name__}: {e}") from None
            names = {int(k): str(v) for k, v in self.yolo.names.items()}
            if classes is None and entry is not None:
                W.check_classes(path, [names[k] for k in sorted(names)], CLASSES)
                W.check_classes(path, entry["classes"], CLASSES)
            try:  # any ultralytics segmentation checkpoint: its names must be ours, or be mapped by classes=
                self.labels = map_classes(names, classes, str(path))
            except ModelError as e:
                raise W.WeightsError(str(e)) from None
            self.classes = tuple(c for c in ALL_CLASSES if c in set(self.labels.values()))
            args = getattr(self.yolo.model, "args", {}) or {}
            self.size = size
            self.imgsz = imgsz or (entry or {}).get("input_size") or int(args.get("imgsz", 416))
        self.weights_path = None if path is None else str(path)
        self.weights_sha256 = None if path is None else W.sha256(path)
        self.weights_entry = None if entry is None else entry["name"]
        self.score_threshold, self.threshold_source = W.operating_threshold(path, entry, {}, score_threshold)

    def predict(self, frame: RGBDFrame | np.ndarray) -> Instances:
        """Instances scoring >= ``score_min`` with masks at the image's resolution (``retina_masks``)."""
        rgb = as_rgb(frame)
        h, w = rgb.shape[:2]
        res = self.yolo.predict(np.ascontiguousarray(rgb[..., ::-1]), imgsz=self.imgsz, conf=self.score_min,
                                device=self.device, retina_masks=True, verbose=False, max_det=100)[0]
        out = Instances(image_size=(h, w))
        if res.boxes is None or len(res.boxes) == 0:
            return out
        cls = res.boxes.cls.cpu().numpy().astype(int)
        conf = res.boxes.conf.cpu().numpy()
        masks = res.masks.data.cpu().numpy() > 0.5 if res.masks is not None else None
        for k in range(len(cls)):
            m = masks[k] if masks is not None and masks[k].shape == (h, w) else None
            if m is None or not m.any():
                continue
            name = self.labels.get(int(cls[k]))
            if name is not None:
                out.append(Instance.from_mask(name, m, score=float(conf[k])))
        out.items.sort(key=lambda i: -i.score)
        return out
