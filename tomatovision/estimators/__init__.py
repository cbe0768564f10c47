"""Estimators of the three papers: approach direction (ellipse rule), pose (phi, theta), fruit-centre position,
and the noise floor (Cramér–Rao bound) of centre estimation."""
from .approach import ApproachEstimate, classify_approach
from .noise_floor import NoiseFloor, noise_floor
from .pose import PoseEstimate, estimate_pose
from .position import PositionEstimate, estimate_position

__all__ = ["ApproachEstimate", "NoiseFloor", "PoseEstimate", "PositionEstimate", "classify_approach", "estimate_pose",
           "estimate_position", "noise_floor"]
