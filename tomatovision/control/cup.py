"""The soft gripper's silicone cup (OnRobot SG-a-H, soft-gripper paper sec. II) and our model of a grasp.

The cup opens to 17-74 mm and must fully envelop the fruit. At the grasp the cup's centre (the TCP) is at
``tcp`` and it came along the unit direction ``v`` (toward the fruit). With ``delta = c - tcp`` split into
``d_par = delta . v`` and ``d_perp = |delta - d_par v|`` and ``r_perp`` the fruit's largest half-extent across v:

* free capture radius ``rho = R - r_perp + compliance`` (R = half the opening): a fruit that enters without
  touching the rim is enveloped;
* from below (v pointing up within ``below_deg``) the fruit falls into the cup ("the object tends to fall in the
  gripper cup"): the radius grows by ``bottom_bonus * r_perp`` and an overshoot lifts the fruit instead of
  pushing it away;
* along the line of sight (any other direction) the hanging fruit is pushed away (the paper's failure): when a
  stem -- its peduncle, the rachis or the main stem -- crosses the cup's swept cylinder before the cup reaches
  the fruit's equator (:func:`stem_contact`), or when the cup overshoots the centre by more than ``axial_push``,
  only an approach within ``push_frac * rho`` of the centre still envelops it;
* a cup that stops more than ``axial_short`` before the centre does not envelop the fruit.

All thresholds are ours (the paper reports outcomes, not tolerances).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..synth.scene import Scene


@dataclass(frozen=True)
class SoftCup:
    opening_m: float = 0.074
    compliance_m: float = 0.003
    axial_short_m: float = 0.010
    axial_push_m: float = 0.010
    push_frac: float = 0.3
    bottom_bonus: float = 0.5
    below_deg: float = 45.0
    sweep_m: float = 0.25
    close_time_s: float = 1.0

    def grasp(self, center, rotation, semi_axes, tcp, v, *, stem_gap_m: float,
              up=(0.0, 0.0, 1.0)) -> tuple[bool, str, dict]:
        """(success, reason, details) of closing the cup at ``tcp`` after approaching along ``v`` (base frame)."""
        v = np.asarray(v, float) / np.linalg.norm(v)
        delta = np.asarray(center, float) - np.asarray(tcp, float)
        d_par = float(delta @ v)
        d_perp = float(np.linalg.norm(delta - d_par * v))
        m_inv = rotation @ np.diag(np.square(np.asarray(semi_axes, float))) @ rotation.T
        P = np.eye(3) - np.outer(v, v)
        r_perp = math.sqrt(max(float(np.linalg.eigvalsh(P @ m_inv @ P)[-1]), 0.0))
        R = 0.5 * self.opening_m
        rho = R - r_perp + self.compliance_m
        below = math.degrees(math.acos(max(-1.0, min(1.0, float(v @ np.asarray(up, float)))))) <= self.below_deg
        info = {"d_par_m": d_par, "d_perp_m": d_perp, "r_perp_m": r_perp, "rho_m": rho, "from_below": below,
                "stem_gap_m": float(stem_gap_m), "pos_err_m": float(np.linalg.norm(delta))}
        if rho <= 0:
            return False, "fruit larger than the cup opening", info
        if d_par > self.axial_short_m:
            return False, f"cup stopped {1000 * d_par:.0f} mm short of the centre", info
        if below:
            radius = rho + self.bottom_bonus * r_perp
            info["capture_radius_m"] = radius
            if d_par < -3 * self.axial_push_m:
                return False, "cup pushed through the fruit from below", info
            return (True, "enveloped", info) if d_perp <= radius else (False, "fruit outside the cup", info)
        pushed = []
        if stem_gap_m < R:
            pushed.append("stem")
        if d_par < -self.axial_push_m:
            pushed.append("overshoot")
        radius = self.push_frac * rho if pushed else rho
        info["capture_radius_m"] = radius
        info["pushed_by"] = "+".join(pushed)
        if d_perp <= radius:
            return True, "enveloped", info
        if pushed:
            return False, f"fruit pushed away ({' and '.join(pushed)}, {1000 * d_perp:.0f} mm off axis)", info
        return False, "fruit outside the cup", info


def stem_contact(scene: Scene, target: int, direction: np.ndarray, *, sweep_m: float = 0.25,
                 stop_frac: float = 0.3, include_fruits: bool = True) -> float:
    """Smallest gap (m) between the approach axis (through the target centre along ``direction``, scene frame)
    and any stem tube -- or other fruit -- in the swept region from ``sweep_m`` before the fruit up to
    ``stop_frac`` of its radius before its centre plane; inf when nothing is there.

    Compare the gap with the cup's opening radius: a smaller gap means the cup rim meets that object.
    """
    f = scene.fruits[target]
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    stop = -stop_frac * float(np.prod(f.semi_axes) ** (1 / 3))
    best = math.inf
    for t in scene.tubes:
        rel = t.points - f.center
        ax = rel @ d
        sel = (ax <= stop) & (ax >= -sweep_m)
        if sel.any():
            lat = np.linalg.norm(rel[sel] - np.outer(ax[sel], d), axis=1) - t.radius
            best = min(best, float(lat.min()))
    if include_fruits:
        for i, g in enumerate(scene.fruits):
            if i == target:
                continue
            rel = g.center - f.center
            ax = float(rel @ d)
            if -sweep_m <= ax <= stop:
                best = min(best, float(np.linalg.norm(rel - ax * d)) - max(g.semi_axes))
    return best
