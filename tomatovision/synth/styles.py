"""The scene styles of the generator, one sampler each: ``v1`` (the benchmark's scenes, byte-stable;
:mod:`.scene`) and ``photo`` (sim-to-real scenes: trusses of 10-20 fruits, serrated leaves, clutter; :mod:`.photo`)."""
from __future__ import annotations

import numpy as np

from .photo import sample_photo_scene
from .scene import STYLES, Scene, sample_v1_scene

__all__ = ["STYLES", "sample_scene"]


def sample_scene(rng: np.random.Generator, z_range=(0.15, 0.8), n_fruit=(3, 7), style: str = "v1") -> Scene:
    """A greenhouse view in the camera frame, sampled in the style ``style`` (``n_fruit``: v1 only)."""
    if style == "photo":
        return sample_photo_scene(rng, z_range)
    if style != "v1":
        raise ValueError(f"unknown scene style {style!r}; known: {list(STYLES)}")
    return sample_v1_scene(rng, z_range, n_fruit)
