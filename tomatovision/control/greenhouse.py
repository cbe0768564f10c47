"""Greenhouse conditions for the control trials (``conditions="greenhouse"``): what a plant row does that the
papers' laboratory (fruits hanging still on wires, in plain view) does not. Units in the names; seeded per trial.

* **The truss swings** (:class:`PlantMotion`): the target hangs from a pivot ``pendulum_m`` above its centre
  (peduncle + truss stalk, 0.08-0.20 m: a period ``2 pi sqrt(L / g)`` of 0.57-0.90 s) and swings as a damped
  pendulum (damping ratio ``damping``; fruit-stem systems: 0.03-0.2). It is still swinging from the last
  harvest at the start (``start_swing_m``), and it is **touched** -- the arm or the trolley brushing the plant,
  a neighbouring fruit picked -- at Poisson times (``touch_rate_hz``), each touch a velocity kick that would
  swing it ``touch_swing_m`` at the fruit. Air flow adds a slow sway (``sway_m`` at ``sway_hz``). The swing
  is a rotation about the pivot, so the fruit's axis tilts by up to swing / L as well. Render mode moves the
  whole plant with the target (the truss and its leaves swing together); fast mode has only the target.
* **A leaf moves in front of it** (:class:`Leaf`, probability ``leaf_prob``): a disc of radius
  ``leaf_radius_m`` (a tomato leaflet, 2-3.5 cm) ``leaf_front_m`` in front of the fruit, beside the line of
  sight (its centre ``leaf_offset`` x (leaf + fruit radius) off it, so that its edge is near the fruit's
  silhouette), swaying ``leaf_sway_m`` at ``leaf_hz``; it hides what
  is behind it in both modes (render: pixels whose ray meets it first are leaf: depth, colour, not target).
* **Depth holes** (fast mode; render mode has the renderer's own): each depth sample on the fruit is missing
  with probability ``hole_frac`` (specular highlights, dark skin); **glare**: with probability ``glare_prob``
  a frame starts a burst of ``glare_frames`` frames without depth on the target (sun saturating the IR
  pattern); **mixed pixels**: with probability ``flying_prob`` a feature point's depth (4 px inside P1 / P2)
  is mixed with what lies behind the rim (``flying_m`` farther).
* **A time limit**: the servo must reach the operation position within ``time_limit_s`` (a harvest cycle
  budget; the paper's mean is 9.40 s a fruit), the cut within the cut timeout as before.
* **Joint limits**: the arm's own (``arm.py``: positions, speeds, accelerations); a trial that ends with a
  joint stopped at its limit is attributed to it (:mod:`tomatovision.evaluation.control`).
* **Where the fruit is**: the start spread is wider than the paper's (``uv_frac`` of the image about the
  centre, ``depth_range_m``), as a trolley stops wherever the row puts it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

CONDITIONS = ("lab", "greenhouse")
G = 9.81


@dataclass(frozen=True)
class Greenhouse:
    """The parameters of the greenhouse conditions (module doc); ``Greenhouse()`` is the shipped set."""

    pendulum_m: tuple[float, float] = (0.08, 0.20)
    damping: float = 0.08
    start_swing_m: tuple[float, float] = (0.0, 0.008)
    touch_rate_hz: float = 0.15
    touch_swing_m: tuple[float, float] = (0.005, 0.020)
    sway_m: tuple[float, float] = (0.001, 0.004)
    sway_hz: tuple[float, float] = (0.2, 0.5)
    leaf_prob: float = 0.7
    leaf_radius_m: tuple[float, float] = (0.020, 0.035)
    leaf_front_m: tuple[float, float] = (0.03, 0.08)
    leaf_offset: tuple[float, float] = (1.0, 1.6)  # its centre off the line of sight, x (leaf + fruit radius)
    leaf_sway_m: tuple[float, float] = (0.005, 0.020)
    leaf_hz: tuple[float, float] = (0.3, 1.0)
    hole_frac: float = 0.15
    glare_prob: float = 0.01
    glare_frames: tuple[int, int] = (3, 10)
    flying_prob: float = 0.08
    flying_m: tuple[float, float] = (0.02, 0.20)
    time_limit_s: float = 10.0
    uv_frac: float = 0.35
    depth_range_m: tuple[float, float] = (0.28, 0.60)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if any(not (isinstance(x, (int, float)) and math.isfinite(x) and x >= 0) for x in vals):
                raise ValueError(f"greenhouse.{f.name} must be finite and >= 0, got {v!r}")
            if isinstance(v, tuple) and (len(v) != 2 or v[0] > v[1]):
                raise ValueError(f"greenhouse.{f.name} must be a (low, high) pair with low <= high, got {v!r}")
        for name in ("leaf_prob", "hole_frac", "glare_prob", "flying_prob", "uv_frac"):
            if getattr(self, name) > 1:
                raise ValueError(f"greenhouse.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if self.pendulum_m[0] <= 0 or self.time_limit_s <= 0:
            raise ValueError("greenhouse.pendulum_m and greenhouse.time_limit_s must be > 0")

    def as_dict(self) -> dict:
        return asdict(self)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix about the unit ``axis`` by ``angle`` rad."""
    k = axis
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _horizontal(rng) -> np.ndarray:
    a = rng.uniform(0, 2 * math.pi)
    return np.array([math.cos(a), math.sin(a), 0.0])


@dataclass
class PlantMotion:
    """The target's swing about ``pivot`` (base frame; +z up): ``pose(t)`` is the rigid motion (4x4) of the
    plant at time t, ``displacement(t)`` the fruit centre's horizontal offset (m). A damped pendulum of
    length L: each swing ``A e^(-zeta w s) sin(w s)`` (touch, s = t - t_k) or ``cos`` (the start swing), with
    ``w = sqrt(g / L)``, plus the air-flow sway; small angles (offset / L)."""

    pivot: np.ndarray
    length_m: float
    damping: float
    swings: list  # (t0, amplitude m, direction (3,), "cos" | "sin")
    sway: tuple  # (amplitude m, frequency Hz, phase rad, direction (3,))

    @classmethod
    def sample(cls, gh: Greenhouse, centre_base: np.ndarray, rng, horizon_s: float) -> "PlantMotion":
        L = rng.uniform(*gh.pendulum_m)
        swings = [(0.0, rng.uniform(*gh.start_swing_m), _horizontal(rng), "cos")]
        t = 0.0
        while gh.touch_rate_hz > 0:
            t += rng.exponential(1.0 / gh.touch_rate_hz)
            if t >= horizon_s:
                break
            swings.append((t, rng.uniform(*gh.touch_swing_m), _horizontal(rng), "sin"))
        sway = (rng.uniform(*gh.sway_m), rng.uniform(*gh.sway_hz), rng.uniform(0, 2 * math.pi), _horizontal(rng))
        return cls(np.asarray(centre_base, float) + np.array([0.0, 0.0, L]), L, gh.damping, swings, sway)

    @property
    def omega(self) -> float:
        return math.sqrt(G / self.length_m)

    def displacement(self, t: float) -> np.ndarray:
        w, z = self.omega, self.damping
        wd = w * math.sqrt(max(1 - z * z, 1e-9))
        d = np.zeros(3)
        for t0, a, u, kind in self.swings:
            s = t - t0
            if s < 0:
                continue
            f = math.cos(wd * s) if kind == "cos" else math.sin(wd * s)
            d += a * math.exp(-z * w * s) * f * u
        a, hz, ph, u = self.sway
        return d + a * math.sin(2 * math.pi * hz * t + ph) * u

    def pose(self, t: float) -> np.ndarray:
        """The plant's rigid motion at time t (base frame): a rotation about the pivot by |d| / L."""
        d = self.displacement(t)
        n = float(np.linalg.norm(d))
        T = np.eye(4)
        if n < 1e-12:
            return T
        axis = np.cross(np.array([0.0, 0.0, -1.0]), d / n)  # the fruit, below the pivot, moves along d
        R = _rot(axis / np.linalg.norm(axis), n / self.length_m)
        T[:3, :3], T[:3, 3] = R, self.pivot - R @ self.pivot
        return T


@dataclass
class Leaf:
    """A leaflet disc (base frame) that sways along ``sway_dir``: ``at(t)`` -> (centre, unit normal, radius)."""

    centre: np.ndarray
    normal: np.ndarray
    radius_m: float
    sway_m: float
    hz: float
    phase: float
    sway_dir: np.ndarray

    @classmethod
    def sample(cls, gh: Greenhouse, fruit_base: np.ndarray, fruit_radius_m: float, cam_base: np.ndarray,
               rng) -> "Leaf | None":
        if rng.uniform() >= gh.leaf_prob:
            return None
        los = np.asarray(cam_base, float) - fruit_base
        los /= np.linalg.norm(los)
        r = rng.uniform(*gh.leaf_radius_m)
        side = np.cross(los, [0.0, 0.0, 1.0])
        side /= np.linalg.norm(side)
        up = np.cross(side, los)
        a = rng.uniform(0, 2 * math.pi)
        off = (r + fruit_radius_m) * rng.uniform(*gh.leaf_offset) * (math.cos(a) * side + math.sin(a) * up)
        c = fruit_base + rng.uniform(*gh.leaf_front_m) * los + off
        return cls(c, los, r, rng.uniform(*gh.leaf_sway_m), rng.uniform(*gh.leaf_hz),
                   rng.uniform(0, 2 * math.pi), _horizontal(rng))

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        s = self.sway_m * math.sin(2 * math.pi * self.hz * t + self.phase)
        return self.centre + s * self.sway_dir, self.normal, self.radius_m

    def in_camera(self, T_base_cam: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        c, n, r = self.at(t)
        R, p = T_base_cam[:3, :3], T_base_cam[:3, 3]
        return R.T @ (c - p), R.T @ n, r


def leaf_depth(dirs: np.ndarray, leaf_cam) -> np.ndarray:
    """Depth z (m) at which rays ``dirs`` (N, 3; z component 1) from the camera centre meet the leaf disc
    (camera frame), inf where they miss it."""
    c, n, r = leaf_cam
    den = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (c @ n) / den
    p = dirs * s[:, None]
    hit = np.isfinite(s) & (s > 0) & (np.einsum("ij,ij->i", p - c, p - c) <= r * r)
    return np.where(hit, s * dirs[:, 2], np.inf)


@dataclass
class DepthFaults:
    """Fast mode's depth faults of one trial (module doc); ``glare()`` advances the burst state a frame."""

    hole_frac: float
    glare_prob: float
    glare_frames: tuple[int, int]
    flying_prob: float
    flying_m: tuple[float, float]
    _left: int = 0

    @classmethod
    def of(cls, gh: Greenhouse) -> "DepthFaults":
        return cls(gh.hole_frac, gh.glare_prob, gh.glare_frames, gh.flying_prob, gh.flying_m)

    def glare(self, rng) -> bool:
        if self._left > 0:
            self._left -= 1
            return True
        if self.glare_prob > 0 and rng.uniform() < self.glare_prob:
            lo, hi = self.glare_frames
            self._left = int(rng.integers(int(lo), int(hi) + 1)) - 1
            return True
        return False


def greenhouse_from(value) -> Greenhouse | None:
    """``None`` / "lab" -> None, "greenhouse" -> Greenhouse(), a dict -> Greenhouse(**dict) (checked)."""
    if value is None or value == "lab":
        return None
    if value == "greenhouse":
        return Greenhouse()
    if isinstance(value, Greenhouse):
        return value
    if isinstance(value, dict):
        known = {f.name for f in fields(Greenhouse)}
        bad = sorted(set(value) - known)
        if bad:
            raise ValueError(f"unknown greenhouse key {bad[0]!r}; known: {sorted(known)}")
        return Greenhouse(**{k: tuple(v) if isinstance(v, list) else v for k, v in value.items()})
    raise ValueError(f"conditions must be one of {CONDITIONS}, got {value!r}")
