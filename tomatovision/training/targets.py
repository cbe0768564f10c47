"""The training targets of one dataset split for the per-pixel networks (stem-seg, unet-seg): RGB-D inputs and
label images (read by :func:`.stem_seg.load_frames` and packed by :func:`.pack.pack`)."""
from __future__ import annotations

import numpy as np

from ..data import DatasetError, load
from ..data.cards import resolve
from ..models.stem_seg import CLASSES, FRUIT, inputs


def dataset_frames(one, split: str = "train", max_frames: int | None = None, fruit: bool = False,
                   fruit_instances: bool = False):
    """(inputs [(4, H, W) float16], labels [(H, W) uint8], path) of a dataset's split: label k = 1 + index in
    CLASSES (with ``fruit``, fruit pixels len(CLASSES) + 1; with ``fruit_instances``, fruit edge
    len(CLASSES) + 1 and fruit core len(CLASSES) + 2, :func:`tomatovision.models.unet_seg.core_mask`), 0
    elsewhere (visible masks: no overlaps)."""
    from ..models.unet_seg import CORE, EDGE, core_mask

    xs, ys = [], []
    path = resolve(one)
    ds = load(path).split(split)
    if not len(ds):
        raise DatasetError(path, "images[].split", f"split {split!r} has no image")
    for k, s in enumerate(ds):
        if max_frames is not None and k >= max_frames:
            break
        y = np.zeros(s.frame.depth.shape, np.uint8)
        for inst in s.instances:
            if inst.class_name in CLASSES:
                y[inst.mask] = 1 + CLASSES.index(inst.class_name)
            elif fruit_instances and inst.class_name == FRUIT:
                m = inst.mask
                y[m] = EDGE
                y[core_mask(m)] = CORE
            elif fruit and inst.class_name == FRUIT:
                y[inst.mask] = 1 + len(CLASSES)
        xs.append(inputs(s.frame.rgb, s.frame.depth).astype(np.float16))
        ys.append(y)
    return xs, ys, path
