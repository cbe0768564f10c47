"""Approach labels of a generated dataset under another label protocol (end-effector radius, sweep length).

The generator's scenes are a function of (seed, frame index, z_range) alone (``frame_rng``), so the true stem
geometry of every frame can be rebuilt without rendering and the sweep rerun with other parameters: exact labels,
not an approximation from the stored gaps. Used by the label-protocol sensitivity study (docs/evaluation.md).
"""
from __future__ import annotations

from .. import sweep
from .generator import frame_rng
from .labels import approach_label
from .styles import sample_scene


def scene_of(info: dict, image_id: int):
    """The scene of a generated frame (tomatovision.synth info: seed, z_range; image ids are frame index + 1)."""
    if info.get("generator") != "tomatovision.synth":
        raise ValueError("only datasets made by tomatovision.synth can be relabelled (info.generator)")
    return sample_scene(frame_rng(int(info["seed"]), int(image_id) - 1), z_range=tuple(info["z_range"]))


def approach_labels(info: dict, image_id: int, fruit_ids, protocol: dict) -> dict[int, str]:
    """{fruit_id: approach label} of a frame's fruits under ``protocol`` (tomatovision.sweep.protocol)."""
    p = sweep.protocol(**protocol)
    scene = scene_of(info, image_id)
    out = {}
    for fid in fruit_ids:
        i = int(fid) - 100 * int(image_id)  # fruit ids are image_id * 100 + scene index (generator.make_frame)
        if not 0 <= i < len(scene.fruits):
            raise ValueError(f"fruit {fid} is not a fruit of the scene of image {image_id}")
        out[int(fid)] = approach_label(scene.fruits[i], scene, p["ee_radius_m"], p["sweep_length_m"])[0]
    return out
