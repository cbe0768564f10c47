"""Fuzzy gain scheduling of the IBVS PD gains (hybrid-visual-servo paper, sec. 3.3, Table 1): a vectorised
Mamdani system.

Inputs: the error e_i and its rate de_i, each normalised to [-1, 1] by a scale and clipped; seven triangular
partitions NB, NM, NS, ZE, PS, PM, PB with peaks at -1, -2/3, ..., 1 (shoulders at the ends). Output: a
normalised gain y in [0, 1] with the four terms the table uses, ST, S, M, B (triangles peaking at 0, 1/3, 2/3, 1).
Inference: min for AND and for the implication ("correlation-minimum"), max aggregation, centroid
defuzzification over a grid of ``n_grid`` points. The gain is ``k_lo + (k_hi - k_lo) * y``.

Reading of Table 1: the paper labels its columns e_1 and its rows e_2 while the text says the two inputs are
e_i and de_i; we read columns as e and rows as de. The same table schedules kp and kd (the paper gives one
table and separate membership functions for kp and kd, Fig. 8, whose values the text does not state).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TERMS_IN = ("NB", "NM", "NS", "ZE", "PS", "PM", "PB")
TERMS_OUT = ("ST", "S", "M", "B")
# Table 1: RULES[row = de term][column = e term]
RULES = (
    ("B", "B", "M", "M", "M", "B", "B"),   # de NB
    ("B", "M", "M", "S", "M", "M", "B"),   # de NM
    ("B", "M", "M", "ST", "M", "M", "B"),  # de NS
    ("B", "M", "S", "ST", "S", "M", "B"),  # de ZE
    ("B", "M", "M", "ST", "M", "M", "B"),  # de PS
    ("B", "M", "M", "S", "M", "M", "B"),   # de PM
    ("B", "B", "M", "M", "M", "B", "B"),   # de PB
)
IN_PEAKS = np.linspace(-1.0, 1.0, 7)
OUT_PEAKS = np.linspace(0.0, 1.0, 4)


def tri_memberships(x: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """Memberships (..., n) of x (...) in triangles centred on evenly spaced ``peaks`` (half-width = spacing),
    with the end terms as shoulders beyond the first/last peak."""
    x = np.asarray(x, float)[..., None]
    w = peaks[1] - peaks[0]
    mu = np.clip(1.0 - np.abs(x - peaks) / w, 0.0, 1.0)
    mu[..., 0] = np.where(x[..., 0] <= peaks[0], 1.0, mu[..., 0])
    mu[..., -1] = np.where(x[..., 0] >= peaks[-1], 1.0, mu[..., -1])
    return mu


@dataclass
class Mamdani:
    """Table 1 as a vectorised Mamdani system: ``y = infer(e, de)`` for arrays of normalised inputs."""

    n_grid: int = 101

    def __post_init__(self) -> None:
        self.y = np.linspace(0.0, 1.0, self.n_grid)
        self.mu_out = tri_memberships(self.y, OUT_PEAKS).T  # (4, n_grid)
        idx = {t: k for k, t in enumerate(TERMS_OUT)}
        flat = np.array([idx[t] for row in RULES for t in row])  # rule r = 7 * i_de + j_e -> output term
        self.order = np.argsort(flat, kind="stable")  # rules grouped by output term
        self.starts = np.searchsorted(flat[self.order], np.arange(4))
        self.w_in = IN_PEAKS[1] - IN_PEAKS[0]

    def infer(self, e, de) -> np.ndarray:
        """Normalised gain y in [0, 1] for inputs e, de (broadcastable arrays; clipped to [-1, 1])."""
        e, de = np.broadcast_arrays(np.asarray(e, float), np.asarray(de, float))
        shape = e.shape
        # after clipping to [-1, 1] the end triangles equal the shoulders
        me = np.maximum(1.0 - np.abs(np.clip(e.reshape(-1, 1), -1, 1) - IN_PEAKS) / self.w_in, 0.0)
        md = np.maximum(1.0 - np.abs(np.clip(de.reshape(-1, 1), -1, 1) - IN_PEAKS) / self.w_in, 0.0)
        w = np.minimum(md[:, :, None], me[:, None, :]).reshape(len(me), 49)  # rule strengths (B, 49)
        strength = np.maximum.reduceat(w[:, self.order], self.starts, axis=1)  # (B, 4) max per output term
        agg = np.minimum(strength[:, :, None], self.mu_out).max(1)  # clipped terms, max-aggregated (B, grid)
        return ((agg @ self.y) / np.maximum(agg.sum(1), 1e-12)).reshape(shape)


@dataclass
class FuzzyGains:
    """Per-channel fuzzy-scheduled PD gains for the five errors e1..e5.

    e_scale, de_scale: normalisation of each error and its rate (units of the errors: px, px, m, rad, rad);
    kp_range, kd_range: (low, high) gain per channel for y = 0 and y = 1.
    """

    e_scale: np.ndarray
    de_scale: np.ndarray
    kp_range: np.ndarray  # (5, 2)
    kd_range: np.ndarray  # (5, 2)
    system: Mamdani | None = None

    def __post_init__(self) -> None:
        self.e_scale = np.asarray(self.e_scale, float)
        self.de_scale = np.asarray(self.de_scale, float)
        self.kp_range = np.asarray(self.kp_range, float)
        self.kd_range = np.asarray(self.kd_range, float)
        self.system = self.system or Mamdani()

    def gains(self, e: np.ndarray, de: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(kp, kd) arrays (5,) for errors e and rates de (5,)."""
        y = self.system.infer(np.asarray(e) / self.e_scale, np.asarray(de) / self.de_scale)
        kp = self.kp_range[:, 0] + (self.kp_range[:, 1] - self.kp_range[:, 0]) * y
        kd = self.kd_range[:, 0] + (self.kd_range[:, 1] - self.kd_range[:, 0]) * y
        return kp, kd


def skfuzzy_reference(n_grid: int = 201):
    """The same system built with scikit-fuzzy's control API (for tests): returns f(e, de) -> y."""
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    u_in = np.linspace(-1.0, 1.0, 601)
    e = ctrl.Antecedent(u_in, "e")
    de = ctrl.Antecedent(u_in, "de")
    y = ctrl.Consequent(np.linspace(0.0, 1.0, n_grid), "y", defuzzify_method="centroid")
    w = 1.0 / 3.0
    for var in (e, de):
        for k, t in enumerate(TERMS_IN):
            p = IN_PEAKS[k]
            var[t] = fuzz.trimf(var.universe, [p - w, p, p + w])
    wo = 1.0 / 3.0
    for k, t in enumerate(TERMS_OUT):
        p = OUT_PEAKS[k]
        y[t] = fuzz.trimf(y.universe, [p - wo, p, p + wo])
    rules = [ctrl.Rule(de[TERMS_IN[r]] & e[TERMS_IN[c]], y[RULES[r][c]]) for r in range(7) for c in range(7)]
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))

    def f(ev: float, dev: float) -> float:
        sim.input["e"] = float(np.clip(ev, -1, 1))
        sim.input["de"] = float(np.clip(dev, -1, 1))
        sim.compute()
        return float(sim.output["y"])

    return f
