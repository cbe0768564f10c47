"""Hybrid visual servo control (hybrid-visual-servo paper, sec. 3.4): PBVS for the coarse point-to-point
localisation, IBVS (fuzzy or constant gains) for the fine alignment, then PBVS again for the cut.

Switching, as the paper lists it: (1) PBVS until ``e_u <= 5, e_v <= 5, e_d <= 0.2``; (2) fuzzy IBVS to the
operation position; (3) PBVS to cut. We read e_u, e_v as |e1|, |e2| in pixels and e_d as |e3| in metres (the
paper gives no unit; 0.2 m is a coarse depth window, consistent with a "coarse" first phase -- 0.2 mm would be
below the depth noise). The PBVS phase is point-to-point (goal fixed from the first measurement); if it reaches
its goal before the condition holds (estimation error), IBVS takes over there. Phase (3) is run by
:class:`~tomatovision.control.harvest.HarvestServo` for every controller, so plain PBVS and IBVS harvest too.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .ibvs import Command, HarvestIBVS
from .pbvs import PBVS
from .perception import Measurement


@dataclass
class HVSC:
    """PBVS -> IBVS switching controller; ``done`` when the IBVS phase has aligned the target."""

    pbvs: PBVS
    ibvs: HarvestIBVS
    switch: tuple[float, float, float] = (5.0, 5.0, 0.2)  # e_u px, e_v px, e_d m
    name: str = "hvsc"
    phase: str = "pbvs"
    switch_times: dict = field(default_factory=dict)

    def reset(self) -> None:
        self.phase = "pbvs"
        self.switch_times = {}
        self.pbvs.reset()
        self.ibvs.reset()

    def command(self, m: Measurement, T_cam_believed: np.ndarray, t: float = 0.0) -> Command:
        if self.phase == "pbvs":
            cmd = self.pbvs.command(m, T_cam_believed)
            e = cmd.errors
            cond = e is not None and abs(e[0]) <= self.switch[0] and abs(e[1]) <= self.switch[1] \
                and abs(e[2]) <= self.switch[2]
            if not (cond or cmd.done):
                cmd.mode = "pbvs"
                return cmd
            self.phase = "ibvs"
            self.switch_times["ibvs"] = t
            self.switch_times["ibvs_by"] = "condition" if cond else "pbvs-goal"
        cmd = self.ibvs.command(m)
        cmd.mode = "ibvs"
        return cmd


@dataclass
class Single:
    """A lone PBVS or IBVS as a harvesting controller (same interface as HVSC)."""

    inner: PBVS | HarvestIBVS
    name: str = ""
    switch_times: dict = field(default_factory=dict)

    def reset(self) -> None:
        self.switch_times = {}
        self.inner.reset()

    def command(self, m: Measurement, T_cam_believed: np.ndarray, t: float = 0.0) -> Command:
        if isinstance(self.inner, PBVS):
            return self.inner.command(m, T_cam_believed)
        return self.inner.command(m)
