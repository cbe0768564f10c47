"""Pinhole camera intrinsics (OpenCV frame: x right, y down, z forward; metres)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

# RealSense colour/depth-aligned intrinsics at 640x480 (approximate factory values) and stereo baselines.
CAMERA_MODELS: dict[str, dict] = {
    "d405": dict(fx=433.0, fy=433.0, cx=320.0, cy=240.0, width=640, height=480, depth_scale=1e-4,
                 baseline_m=0.018, subpixel_px=0.08, min_z=0.07, max_z=1.0),
    "d435": dict(fx=383.0, fy=383.0, cx=320.0, cy=240.0, width=640, height=480, depth_scale=1e-3,
                 baseline_m=0.050, subpixel_px=0.08, min_z=0.28, max_z=3.0),
    # a 1024 x 768 photo camera (63 deg HFOV) for the sim-to-real card; its depth is rendered with the D435's
    # stereo model so that RGB-D tools run (real photos have none: the models train with depth dropped out)
    "phone": dict(fx=840.0, fy=840.0, cx=512.0, cy=384.0, width=1024, height=768, depth_scale=1e-3,
                  baseline_m=0.050, subpixel_px=0.08, min_z=0.2, max_z=3.0),
    "ideal": dict(fx=433.0, fy=433.0, cx=320.0, cy=240.0, width=640, height=480, depth_scale=1e-4,
                  baseline_m=0.0, subpixel_px=0.0, min_z=0.0, max_z=10.0),
}


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics; ``depth_scale`` is metres per unit of the stored uint16 depth PNG."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    depth_scale: float = 1e-3
    model: str = "pinhole"

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy", "depth_scale"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"intrinsics.{name} must be a finite number, got {v!r}")
        for name in ("fx", "fy", "depth_scale", "width", "height"):
            if getattr(self, name) <= 0:
                raise ValueError(f"intrinsics.{name} must be positive, got {getattr(self, name)!r}")

    @classmethod
    def from_model(cls, name: str) -> "CameraIntrinsics":
        """Intrinsics of a named camera (``d405``, ``d435``, ``ideal``)."""
        if name not in CAMERA_MODELS:
            raise ValueError(f"unknown camera {name!r}; known: {sorted(CAMERA_MODELS)}")
        m = CAMERA_MODELS[name]
        return cls(m["fx"], m["fy"], m["cx"], m["cy"], m["width"], m["height"], m["depth_scale"], name)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def project(self, xyz: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) to pixel coordinates (..., 2) (u right, v down)."""
        xyz = np.asarray(xyz, dtype=float)
        z = xyz[..., 2]
        return np.stack([self.fx * xyz[..., 0] / z + self.cx, self.fy * xyz[..., 1] / z + self.cy], axis=-1)

    def backproject(self, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) with depth z (...) in metres to camera-frame points (..., 3)."""
        uv = np.asarray(uv, dtype=float)
        z = np.asarray(z, dtype=float)
        x = (uv[..., 0] - self.cx) * z / self.fx
        y = (uv[..., 1] - self.cy) * z / self.fy
        return np.stack([x, y, z], axis=-1)

    def rays(self) -> np.ndarray:
        """Unit-z ray directions (H, W, 3) through pixel centres (pixel (u, v) centre at u, v)."""
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float32), np.arange(self.height, dtype=np.float32))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], axis=-1)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "CameraIntrinsics":
        return cls(float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]), int(d["width"]),
                   int(d["height"]), float(d.get("depth_scale", 1e-3)), str(d.get("model", "pinhole")))
