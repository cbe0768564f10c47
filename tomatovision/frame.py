"""One RGB-D frame."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import CameraIntrinsics


@dataclass
class RGBDFrame:
    """RGB uint8 (H, W, 3), depth float32 metres (H, W) with 0 = invalid, and the camera that took it."""

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    frame_id: int | str = 0

    def __post_init__(self) -> None:
        h, w = self.intrinsics.height, self.intrinsics.width
        if self.rgb.dtype != np.uint8 or self.rgb.shape != (h, w, 3):
            raise ValueError(f"rgb must be uint8 ({h}, {w}, 3), got {self.rgb.dtype} {self.rgb.shape}")
        if self.depth.shape != (h, w):
            raise ValueError(f"depth must be ({h}, {w}), got {self.depth.shape}")
        if self.depth.dtype != np.float32:
            self.depth = self.depth.astype(np.float32)

    def __repr__(self) -> str:
        v = self.depth[self.depth > 0]
        z = f"{float(v.min()):.3f}-{float(v.max()):.3f} m" if v.size else "none"
        return (f"RGBDFrame(id={self.frame_id!r}, {self.intrinsics.width}x{self.intrinsics.height}, "
                f"camera={self.intrinsics.model!r}, depth {100 * v.size / self.depth.size:.0f} % valid, {z})")

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of pixels with a depth reading."""
        return self.depth > 0

    def points(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Camera-frame points (N, 3) of the valid depth pixels inside ``mask`` (all valid pixels if None)."""
        sel = self.valid if mask is None else (self.valid & mask.astype(bool))
        v, u = np.nonzero(sel)
        return self.intrinsics.backproject(np.stack([u, v], axis=-1), self.depth[v, u])
