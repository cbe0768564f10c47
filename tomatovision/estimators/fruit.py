"""Every estimator on one predicted fruit: its 3-D centre (``cap-mean`` on the mask, sec. III.B of
hybrid-visual-servo-cherry-tomato.txt), its pose (``conjugate``: phi, theta, eqs. (1)-(2) and ours) and its
approach direction (``sweep-3d`` on the frame's stem pixels), each with the reason when it refuses.

The result is what ``tomatovision predict`` writes per fruit and what the review page stores as an accepted
fruit's ``estimated_3d`` (``label_source: "estimated"``): estimates, never labels to score these estimators
against.
"""
from __future__ import annotations

import numpy as np

from .. import sweep
from ..frame import RGBDFrame

POSITION_METHOD = "cap-mean"
POSE_METHOD = "conjugate"
APPROACH_METHOD = "sweep-3d"
STEM_CLASSES = ("peduncle", "main_stem")  # the sweep's obstacles
NO_DEPTH = "the frame has no depth (RGB only): no 3-D centre, pose or approach"


def _num(x, nd: int = 5):
    return None if x is None else round(float(x), nd)


def frame_has_depth(frame: RGBDFrame) -> bool:
    return bool(np.any(frame.depth > 0))


def dataset_settings(info: dict | None) -> dict:
    """What the estimators take from a dataset's ``info``: the label protocol (``ee_radius_m``,
    ``sweep_length_m``; None where it has none or a bad one: the defaults) and the depth noise scale."""
    info = info or {}
    try:
        protocol = sweep.protocol_of(info)
    except ValueError:
        protocol = None
    return {"protocol": protocol, "noise_scale": float(info.get("noise_scale", 1.0))}


def place_fruits(frame: RGBDFrame, fruit_masks) -> list:
    """:func:`approach_sweep.place_fruit` of each mask (None for an empty one), once per frame: the peduncle
    continuation and each fruit's sweep share it."""
    from .approach_sweep import place_fruit

    return [place_fruit(m, frame.depth, frame.intrinsics) if m.any() else None
            for m in (np.asarray(m, bool) for m in fruit_masks)]


def stem_observation(frame: RGBDFrame, stem_mask: np.ndarray | None, noise_scale: float = 1.0, *,
                     peduncle_mask: np.ndarray | None = None, fruit_masks=(), placed: list | None = None):
    """The frame's stem pixels with cleaned depth, once per frame (:func:`approach_sweep.observe_stems`), each
    peduncle hidden behind one of ``fruit_masks`` continued to that fruit's surface
    (:func:`approach_sweep.continue_behind`, as ``evaluate approach`` does); None without stem pixels or depth.
    placed: :func:`place_fruits` of ``fruit_masks`` when the caller has it."""
    from .approach_sweep import continue_behind, observe_stems

    if stem_mask is None or not stem_mask.any() or not frame_has_depth(frame):
        return None
    obs = observe_stems(stem_mask, frame.depth, frame.intrinsics, noise_scale=noise_scale)
    if peduncle_mask is None or not peduncle_mask.any():
        return obs
    placed = place_fruits(frame, fruit_masks) if placed is None else placed
    fruits = [(np.asarray(m, bool), p[0][0], p[0][1], (0, 0))  # the whole frame: no offset
              for m, p in zip(fruit_masks, placed) if p is not None and p[0] is not None]
    return continue_behind(obs, peduncle_mask, fruits, frame.depth, frame.intrinsics, noise_scale=noise_scale)


def estimate_fruit(frame: RGBDFrame, fruit_mask: np.ndarray, *, stems=None, peduncle_mask: np.ndarray | None = None,
                   other_fruits_mask: np.ndarray | None = None, protocol: dict | None = None,
                   noise_scale: float = 1.0, with_stems: bool = True, placed=None) -> dict:
    """Centre, pose and approach of one fruit mask (bool (H, W)) in ``frame``; a JSON-able dict.

    stems: :func:`stem_observation` of the frame (None: no stem seen; the sweep then has nothing to avoid and
    says so). with_stems False: the model predicts no stems, so the approach is refused with that reason.
    protocol: the label protocol (``ee_radius_m``, ``sweep_length_m``; default the dataset default).
    placed: this mask's entry of :func:`place_fruits` when the caller has it (not placed again).
    Keys: ``center_m`` [x, y, z] | None, ``radius_m``, ``phi_deg``, ``theta_deg``, ``approach``, and
    ``reasons`` {position, pose, approach}: None where the estimate was made, else why not.
    """
    from .approach_sweep import classify_approach_sweep
    from .pose import estimate_pose
    from .position import estimate_position

    fruit_mask = np.asarray(fruit_mask, bool)
    out = {"label_source": "estimated",
           "methods": {"position": POSITION_METHOD, "pose": POSE_METHOD, "approach": APPROACH_METHOD},
           "center_m": None, "radius_m": None, "phi_deg": None, "theta_deg": None, "approach": None,
           "reasons": {"position": None, "pose": None, "approach": None}}
    if not fruit_mask.any():
        out["reasons"] = dict.fromkeys(out["reasons"], "empty mask")
        return out
    if not frame_has_depth(frame):
        out["reasons"] = dict.fromkeys(out["reasons"], NO_DEPTH)
        return out
    pos = estimate_position(frame, mask=fruit_mask, method=POSITION_METHOD, region="mask")
    if pos.ok:
        out["center_m"] = [_num(c) for c in pos.center]
        out["radius_m"] = _num(pos.radius_m)
    else:
        out["reasons"]["position"] = pos.reason
    pose = estimate_pose(fruit_mask, frame.depth, frame.intrinsics, theta_mode=POSE_METHOD,
                         peduncle_mask=peduncle_mask, other_fruits_mask=other_fruits_mask)
    if pose.ok:
        out["phi_deg"], out["theta_deg"] = _num(pose.phi_deg, 2), _num(pose.theta_deg, 2)
    else:
        out["reasons"]["pose"] = pose.reason
    if not with_stems:
        out["reasons"]["approach"] = "the model predicts no peduncle or main stem: the sweep has nothing to test"
        return out
    prot = protocol or {"ee_radius_m": sweep.EE_RADIUS_M, "sweep_length_m": sweep.SWEEP_LENGTH_M}
    res = classify_approach_sweep(fruit_mask, None, frame.depth, frame.intrinsics, points=stems,
                                  radius=prot["ee_radius_m"], length=prot["sweep_length_m"],
                                  noise_scale=noise_scale, placed=placed)  # stems None: nothing to avoid
    if res.ok:
        out["approach"] = res.label
        if stems is None:
            out["approach_note"] = "no stem pixels predicted in the frame: every direction looked free"
    else:
        out["reasons"]["approach"] = res.reason
    return out
