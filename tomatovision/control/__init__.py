"""Arm controllers in simulation: a UR arm with an eye-in-hand RGB-D camera over a generated plant.

First paper (hybrid-visual-servo-cherry-tomato.txt): PBVS, IBVS (constant or fuzzy PD gains) and their hybrid
HVSC with a cutting sleeve. Second paper (soft-gripper-faster-rcnn-sphere-fit.txt): the grasp procedures L1VA,
L2VA, B2VA with a soft cup. See docs/control.md. roboticstoolbox is imported only when an arm is built.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "Arm": "arm", "FreeCamera": "arm", "home_camera_pose": "arm",
    "CameraSim": "sim", "World": "sim", "transform_scene": "sim",
    "Measurement": "perception", "fast_measurement": "perception", "frame_measurement": "perception",
    "PBVS": "pbvs", "HarvestIBVS": "ibvs", "PointIBVS": "ibvs", "HarvestGoal": "ibvs",
    "interaction_matrix": "ibvs", "harvest_errors": "ibvs", "default_gains": "ibvs",
    "Mamdani": "fuzzy", "FuzzyGains": "fuzzy", "HVSC": "hvsc", "Sleeve": "sleeve", "SoftCup": "cup",
    "HarvestServo": "harvest", "make_controller": "harvest", "GraspServo": "grasp", "direction": "grasp",
    "from2vec": "grasp", "l2va_view": "grasp", "b2va_view": "grasp", "grasp_pose": "grasp",
    "PointServo": "points", "VisualServo": "episode", "Outcome": "episode", "Snapshot": "episode",
    "TrialConfig": "episode_factory", "run_trial": "episode_factory", "evaluate": "evaluate",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
