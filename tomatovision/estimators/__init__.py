"""Estimators of the three papers: approach direction (ellipse rule), pose (phi, theta), fruit-centre position,
and the noise floor (Cramér–Rao bound) of centre estimation."""
from .approach import ApproachResult, classify_approach
from .noise_floor import NoiseFloor, noise_floor
from .pose import PoseResult, estimate_pose
from .position import PositionResult, estimate_position

__all__ = ["ApproachResult", "NoiseFloor", "PoseResult", "PositionResult", "classify_approach", "estimate_pose",
           "estimate_position", "noise_floor"]
