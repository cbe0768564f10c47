"""Image-based visual servoing: the point-feature interaction matrix (eq. (4)), the five harvesting errors
(eqs. (5)-(8)) with their PD laws (eqs. (9), (11)-(13)) of the hybrid-visual-servo paper, and the classic
point-feature IBVS ``v = -lambda L^+ (s - s*)`` used for the standard tests of the IBVS literature.

Signs. The camera frame is OpenCV's (z forward), so a point's depth obeys ``dz/dt = -v_z``, the polar angle
``dphi/dt = +w_z`` and, for phi = 0, the azimuth ``dtheta/dt = -w_x``. The laws are applied with the signs that
give exactly the paper's closed-loop error dynamics:

* eq. (9)  ``v_x = kp1 e1 + kd1 de1``, ``v_y = kp2 e2 + kd2 de2``  -> eq. (10);
* eq. (11) ``v_z = -kp3 e3 + kd3 de3``                             -> eq. (14), ``de3 = -kp3/(1 - kd3) e3``;
* eq. (12) ``w_x = -(kp4 e4 + kd4 de4)``                           -> eq. (15) (without the 1 + theta^2
  factor, which comes from differentiating tan^-1 of a ratio; our feature is the angle itself);
* eq. (13) ``w_z = kp5 e5 + kd5 de5``                              -> eq. (16) likewise.

eqs. (11)-(13) act "when e1 = e2 = 0": they are enabled once |e1|, |e2| <= ``align_px`` (and disabled again
above twice that). ``decouple=True`` (ours, default) adds to (v_x, v_y) the translation that cancels the image
motion the other three commands cause through eq. (4) (the rotation columns of L); the paper's eq. (10)
neglects it, which with an eye-in-hand camera rotating about its own centre drags the fruit off-centre.
e4 and e5 are used in radians by the laws and reported in degrees.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..camera import CameraIntrinsics
from ..conventions import wrap_axial_deg
from .fuzzy import FuzzyGains
from .perception import Measurement

ERROR_NAMES = ("e1_px", "e2_px", "e3_m", "e4_deg", "e5_deg")


def interaction_matrix(u: float, v: float, Z: float, f: float) -> np.ndarray:
    """Eq. (4): the 2x6 image Jacobian of a point at pixel (u, v) relative to the principal point, depth Z (m),
    focal length f (px); columns (v_x, v_y, v_z, w_x, w_y, w_z) of the camera twist in the camera frame."""
    return np.array([[-f / Z, 0.0, u / Z, u * v / f, -(f * f + u * u) / f, v],
                     [0.0, -f / Z, v / Z, (f * f + v * v) / f, -u * v / f, -u]])


def stacked_interaction(uv: np.ndarray, Z: np.ndarray, f: float) -> np.ndarray:
    """(2N, 6) interaction matrix of N points (pixel coordinates relative to the principal point)."""
    return np.vstack([interaction_matrix(p[0], p[1], z, f) for p, z in zip(uv, Z)])


@dataclass
class HarvestGoal:
    """The operation position: centroid at (u0, v0) px, centroid depth z_d (m), angles phi_d, theta_d (deg).
    Defaults: the paper's sec. 4.1 (image centre, 370 mm) with the fruit's axis along the image v axis."""

    u0: float
    v0: float
    z_d: float = 0.37
    phi_d: float = 0.0
    theta_d: float = 0.0

    @classmethod
    def centre_of(cls, intr: CameraIntrinsics, **kw) -> "HarvestGoal":
        return cls(intr.cx, intr.cy, **kw)


def harvest_errors(m: Measurement, goal: HarvestGoal) -> np.ndarray:
    """Eqs. (5)-(8): (e1, e2) = (u - u0, v - v0) px, e3 = z_d - z_c m, e4 = theta_d - theta, e5 = phi_d - phi
    (degrees; e5 wrapped as an axial angle to (-90, 90])."""
    return np.array([m.u - goal.u0, m.v - goal.v0, goal.z_d - m.zc, goal.theta_d - m.theta_deg,
                     wrap_axial_deg(goal.phi_d - m.phi_deg)])


@dataclass
class ConstantGains:
    """Constant PD gains per channel (units: e in px, px, m, rad, rad; outputs m/s and rad/s)."""

    kp: np.ndarray
    kd: np.ndarray

    def gains(self, e: np.ndarray, de: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.kp, self.kd


def default_gains(intr: CameraIntrinsics, z_ref: float = 0.37, rate: float = 1.5, fuzzy: bool = False):
    """Gains giving a closed-loop rate of about ``rate`` 1/s on every channel at depth ``z_ref``.

    Constant: kp1 = kp2 = rate * z/f (m/s per px), kd1 = kd2 = 0.2 z/f, kp3..kp5 = rate, kd3..kd5 = 0.2.
    Fuzzy: the same values scaled by 0.5 (y = 0, "ST") to 1.6 (y = 1, "B") for kp and by 0.5 to 1.5 for kd
    (kd3 stays below 1, the stability bound after eq. (17)); inputs normalised by 100 px, 100 px, 0.1 m,
    20 deg, 30 deg and rates by 200 px/s, 200 px/s, 0.1 m/s, 20 deg/s, 30 deg/s.
    """
    s = z_ref / intr.fx
    kp = np.array([rate * s, rate * s, rate, rate, rate])
    kd = np.array([0.2 * s, 0.2 * s, 0.2, 0.2, 0.2])
    if not fuzzy:
        return ConstantGains(kp, kd)
    return FuzzyGains(e_scale=[100.0, 100.0, 0.1, math.radians(20), math.radians(30)],
                      de_scale=[200.0, 200.0, 0.1, math.radians(20), math.radians(30)],
                      kp_range=np.c_[0.5 * kp, 1.6 * kp], kd_range=np.c_[0.5 * kd, np.minimum(1.5 * kd, 0.9)])


@dataclass
class Command:
    """One control output: camera twist (camera frame), the controller's mode, errors, whether it is done."""

    twist: np.ndarray
    mode: str
    errors: np.ndarray | None = None
    done: bool = False
    info: dict = field(default_factory=dict)


@dataclass
class HarvestIBVS:
    """PD IBVS on the five harvesting errors (eqs. (5)-(13)); constant or fuzzy gains.

    Converged ("aligned") when |e| <= ``tol`` (px, px, m, deg, deg) for ``hold`` consecutive frames.
    Derivatives: backward differences of successive measurements, low-pass filtered with ``alpha``.
    """

    intrinsics: CameraIntrinsics
    goal: HarvestGoal
    gains: ConstantGains | FuzzyGains
    dt: float = 1.0 / 30.0
    align_px: float = 10.0
    tol: tuple = (4.0, 4.0, 0.006, 3.0, 3.0)
    hold: int = 3
    alpha: float = 0.4
    decouple: bool = True
    name: str = "ibvs"

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._e_prev: np.ndarray | None = None
        self._de = np.zeros(5)
        self._staged = False
        self._count = 0

    def command(self, m: Measurement, *_args) -> Command:
        if not m.ok:
            self._e_prev = None
            return Command(np.zeros(6), self.name, None, False, {"reason": m.reason})
        e = harvest_errors(m, self.goal)
        e_ctl = e.copy()
        e_ctl[3:] = np.radians(e_ctl[3:])
        if self._e_prev is not None:
            raw = (e_ctl - self._e_prev) / self.dt
            self._de = self.alpha * raw + (1 - self.alpha) * self._de
        self._e_prev = e_ctl
        kp, kd = self.gains.gains(e_ctl, self._de)
        pd = kp * e_ctl + kd * self._de
        lateral = max(abs(e[0]), abs(e[1]))
        if lateral <= self.align_px:
            self._staged = True
        elif lateral > 2 * self.align_px:
            self._staged = False
        tw = np.zeros(6)
        tw[0], tw[1] = pd[0], pd[1]
        if self._staged:
            tw[2] = -kp[2] * e_ctl[2] + kd[2] * self._de[2]
            tw[3] = -pd[3]
            tw[5] = pd[4]
            if self.decouple:
                f = self.intrinsics.fx
                z = max(m.zc, 0.05)
                L = interaction_matrix(m.u - self.intrinsics.cx, m.v - self.intrinsics.cy, z, f)
                induced = L[:, 2:] @ tw[2:]
                tw[:2] += (z / f) * induced  # cancels -(f/Z) v_xy against the induced image motion
        within = bool(np.all(np.abs(e) <= np.asarray(self.tol)))
        self._count = self._count + 1 if within else 0
        return Command(tw, self.name, e, self._count >= self.hold, {"kp": kp, "kd": kd})


@dataclass
class PointIBVS:
    """Classic IBVS on N point features: ``v = -lambda L^+ (s - s*)`` with L (eq. (4)) at the current depths
    (``depth="current"``) or at the desired ones (``"desired"``) or their mean (``"mean"``)."""

    intrinsics: CameraIntrinsics
    s_star: np.ndarray  # (N, 2) desired pixels
    z_star: np.ndarray  # (N,) desired depths
    lam: float = 0.8
    depth: str = "current"
    tol_px: float = 1.0
    name: str = "ibvs-points"

    def command(self, uv: np.ndarray, z: np.ndarray) -> Command:
        c = np.array([self.intrinsics.cx, self.intrinsics.cy])
        f = self.intrinsics.fx
        e = (uv - self.s_star).reshape(-1)
        if self.depth == "current":
            L = stacked_interaction(uv - c, z, f)
        elif self.depth == "desired":
            L = stacked_interaction(self.s_star - c, self.z_star, f)
        elif self.depth == "mean":
            L = 0.5 * (stacked_interaction(uv - c, z, f) + stacked_interaction(self.s_star - c, self.z_star, f))
        else:
            raise ValueError(f"depth must be current | desired | mean, got {self.depth!r}")
        tw = -self.lam * np.linalg.pinv(L) @ e
        err = float(np.abs(e).max())
        return Command(tw, self.name, e, err <= self.tol_px, {"max_err_px": err})
