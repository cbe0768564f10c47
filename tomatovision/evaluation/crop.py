"""Per-fruit crops: the estimators' inputs cut to a window around the fruit, with intrinsics shifted to match.

A pinhole camera cropped to columns x0.. and rows y0.. is the camera with (cx - x0, cy - y0) and the window's
size, so 3-D results (centres, axes, depths) are unchanged and pixel results shift by (x0, y0). The window
keeps a margin of at least one pixel wherever the image continues, so a mask touches the window's edge only
where it touches the image's edge: "truncated" flags and border rules keep their meaning. Cropping changes
nothing but the cost (full-image contour, morphology and ray computations become window-sized).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..camera import CameraIntrinsics
from ..frame import RGBDFrame


@dataclass
class Crop:
    """A window (rows y0:y1, cols x0:x1) of one frame and the frame's crop with shifted intrinsics."""

    x0: int
    y0: int
    x1: int
    y1: int
    frame: RGBDFrame  # cropped (views of the full arrays)

    @property
    def slices(self) -> tuple[slice, slice]:
        return slice(self.y0, self.y1), slice(self.x0, self.x1)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.frame.intrinsics

    @property
    def depth(self) -> np.ndarray:
        return self.frame.depth

    def cut(self, image: np.ndarray) -> np.ndarray:
        """The window of a full-size array."""
        return image[self.y0:self.y1, self.x0:self.x1]

    def box(self, bbox) -> tuple[float, float, float, float]:
        """A full-image COCO xywh box in window coordinates."""
        x, y, w, h = bbox
        return (float(x) - self.x0, float(y) - self.y0, float(w), float(h))

    def to_full(self, uv) -> tuple[float, float] | None:
        """A window pixel (u, v) in full-image coordinates."""
        if uv is None:
            return None
        return (float(uv[0]) + self.x0, float(uv[1]) + self.y0)

    def contains_window(self, u0: float, v0: float, u1: float, v1: float, shape: tuple[int, int]) -> bool:
        """Whether the full-image pixel range [u0, u1] x [v0, v1], clipped to the image, lies in the window."""
        h, w = shape
        return (max(0.0, u0) >= self.x0 and min(w - 1.0, u1) <= self.x1 - 1
                and max(0.0, v0) >= self.y0 and min(h - 1.0, v1) <= self.y1 - 1)


def crop_window(bbox, shape: tuple[int, int], margin: int) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of a COCO xywh box grown by ``margin`` (>= 1) pixels, clipped to the image."""
    h, w = shape
    x, y, bw, bh = (float(t) for t in bbox)
    m = max(1, int(margin))
    x0 = max(0, int(math.floor(x)) - m)
    y0 = max(0, int(math.floor(y)) - m)
    x1 = min(w, int(math.ceil(x + bw)) + m)
    y1 = min(h, int(math.ceil(y + bh)) + m)
    return x0, y0, max(x1, x0 + 1), max(y1, y0 + 1)


def crop_frame(frame: RGBDFrame, window: tuple[int, int, int, int]) -> Crop:
    """The frame cut to ``window`` (views, no copy) with intrinsics shifted by the window's origin."""
    x0, y0, x1, y1 = window
    intr = frame.intrinsics
    ci = dataclasses.replace(intr, cx=intr.cx - x0, cy=intr.cy - y0, width=int(x1 - x0), height=int(y1 - y0))
    sub = RGBDFrame.__new__(RGBDFrame)  # skip __post_init__: the views already have the right dtypes
    sub.rgb, sub.depth, sub.intrinsics, sub.frame_id = (frame.rgb[y0:y1, x0:x1], frame.depth[y0:y1, x0:x1], ci,
                                                        frame.frame_id)
    return Crop(x0, y0, x1, y1, sub)


def fruit_crop(frame: RGBDFrame, bbox, grow: float = 0.6, pad: int = 4) -> Crop:
    """Window around a fruit box with margin ``grow * max(w, h) + pad`` (room for the approach rule's E_out)."""
    margin = int(math.ceil(grow * max(float(bbox[2]), float(bbox[3])))) + int(pad)
    return crop_frame(frame, crop_window(bbox, frame.depth.shape, margin))
