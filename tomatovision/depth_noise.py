"""Stereo depth-noise models of the RealSense cameras (D405, D435) and the ideal sensor.

RMS depth error grows with z^2: sigma_z = z^2 * sigma_d / (f * b), with sigma_d the sub-pixel disparity
error (px), f the focal length (px) and b the stereo baseline (m) (Intel's depth-RMS formula).
Holes: no reading on dark pixels, on specular highlights, at grazing incidence and outside [min_z, max_z].
Flying pixels: at depth discontinuities a pixel may take a value between foreground and background.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import CAMERA_MODELS


@dataclass(frozen=True)
class DepthNoiseModel:
    name: str
    fx: float
    baseline_m: float
    subpixel_px: float
    min_z: float
    max_z: float
    dark_threshold: float = 0.06  # albedo*shading below this: no texture for stereo matching -> hole
    grazing_cos: float = 0.12  # |cos(incidence)| below this -> hole
    specular_threshold: float = 0.92  # specular intensity above this -> hole
    flying_prob: float = 0.5  # probability an edge pixel becomes a flying pixel

    @classmethod
    def for_camera(cls, name: str, scale: float = 1.0) -> "DepthNoiseModel":
        """The model of a named camera; ``scale`` multiplies the RMS (for noise sweeps)."""
        m = CAMERA_MODELS[name]
        return cls(name, m["fx"], m["baseline_m"], m["subpixel_px"] * scale, m["min_z"], m["max_z"])

    @property
    def ideal(self) -> bool:
        return self.subpixel_px == 0.0 or self.baseline_m == 0.0

    def sigma_z(self, z) -> np.ndarray:
        """RMS depth error (m) at depth z (m)."""
        z = np.asarray(z, dtype=float)
        if self.ideal:
            return np.zeros_like(z)
        return z * z * self.subpixel_px / (self.fx * self.baseline_m)
