"""The episode machinery, after Machine Vision Toolbox's ``VisualServo``: an abstract ``step()``, a history of
per-step snapshots, a ``run()`` loop and ``plot_*`` methods.

A subclass implements :meth:`VisualServo.step` (observe, command, move, record) and returns ``None`` to go on
or a terminal status string; :meth:`run` calls it at the camera rate until a status comes or ``T_max`` passes
(status ``"timeout"``).
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

NAN5 = np.full(5, np.nan)


@dataclass
class Snapshot:
    """One control period: time (s), controller mode, joints (rad), camera pose (base frame), commanded camera
    twist (camera frame), measured features (u, v, zc, phi, theta) and errors e1..e5 (px, px, m, deg, deg;
    NaN when the target was not measured), and the true errors when recorded."""

    t: float
    mode: str
    q: np.ndarray
    cam_pos: np.ndarray
    cam_R: np.ndarray
    twist: np.ndarray
    ok: bool
    features: np.ndarray
    errors: np.ndarray
    errors_true: np.ndarray | None = None


@dataclass
class Outcome:
    """How an episode ended. ``failure`` is "" on success, else "lost" (target lost from view / never
    acquired), "timeout" (not converged in time) or "missed" (capture / grasp failed)."""

    success: bool
    failure: str
    detail: str
    time_s: float  # simulated time until the capture / grasp
    switch_times: dict = field(default_factory=dict)
    final: dict = field(default_factory=dict)
    steps: int = 0
    extra_time_s: float = 0.0  # mechanism time added for the harvest time (sleeve stroke, cup closing)

    @property
    def harvest_time_s(self) -> float:
        return self.time_s + self.extra_time_s


class VisualServo(ABC):
    """Base of all episodes: holds the arm, the camera simulation, the clock and the history."""

    def __init__(self, arm, camera, *, T_max: float = 20.0, record_truth: bool = False, name: str = ""):
        if not (T_max > 0 and math.isfinite(T_max)):
            raise ValueError(f"T_max must be a positive number of seconds, got {T_max!r}")
        self.arm = arm
        self.camera = camera
        self.dt = float(arm.dt)
        self.T_max = float(T_max)
        self.record_truth = record_truth
        self.name = name or type(self).__name__
        self.history: list[Snapshot] = []
        self.t = 0.0
        self.k = 0
        self.switch_times: dict[str, float] = {}

    @abstractmethod
    def step(self) -> str | None:
        """One control period; returns None to continue or a terminal status."""

    def outcome(self, status: str) -> Outcome:
        """The Outcome for a terminal status (subclasses add details)."""
        ok = status == "success"
        return Outcome(ok, "" if ok else status, status, self.t, dict(self.switch_times), {}, self.k)

    def run(self) -> Outcome:
        status = None
        world = getattr(self.camera, "world", None)
        while status is None:
            if self.t >= self.T_max - 1e-9:
                status = "timeout"
                break
            if world is not None:
                world.t = self.t  # a moving plant (greenhouse conditions) is seen where it is now
            status = self.step()
            self.k += 1
            self.t = self.k * self.dt
        return self.outcome(status)

    def record(self, mode: str, twist, ok: bool, features=None, errors=None, errors_true=None) -> None:
        T = self.arm.camera_pose()
        self.history.append(Snapshot(self.t, mode, np.array(self.arm.q, float), T[:3, 3].copy(), T[:3, :3].copy(),
                                     np.asarray(twist, float).copy(), ok,
                                     NAN5 if features is None else np.asarray(features, float),
                                     NAN5 if errors is None else np.asarray(errors, float),
                                     None if errors_true is None else np.asarray(errors_true, float)))

    # ---- history as arrays ------------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        """The history as arrays: t (K,), q (K, 6), cam_pos (K, 3), twist (K, 6), errors (K, 5), features,
        errors_true (K, 5, NaN when not recorded), mode (K,) str."""
        h = self.history
        if not h:
            return {k: np.zeros((0,)) for k in ("t", "q", "cam_pos", "twist", "errors", "features", "mode")}
        return {"t": np.array([s.t for s in h]), "q": np.array([s.q for s in h]),
                "cam_pos": np.array([s.cam_pos for s in h]), "twist": np.array([s.twist for s in h]),
                "errors": np.array([s.errors for s in h]), "features": np.array([s.features for s in h]),
                "errors_true": np.array([NAN5 if s.errors_true is None else s.errors_true for s in h]),
                "mode": np.array([s.mode for s in h])}

    # ---- plots (matplotlib, Agg) -------------------------------------------------------------------------
    def plot_error(self, path=None, title: str | None = None):
        from .plots import plot_errors

        return plot_errors(self, path, title)

    def plot_camera_path(self, path=None, title: str | None = None):
        from .plots import plot_camera_path

        return plot_camera_path(self, path, title)

    def plot_joints(self, path=None, title: str | None = None):
        from .plots import plot_joints

        return plot_joints(self, path, title)

    def plot_twist(self, path=None, title: str | None = None):
        from .plots import plot_twist

        return plot_twist(self, path, title)
