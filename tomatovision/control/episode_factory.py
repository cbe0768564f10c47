"""Build a ready-to-run episode (arm, camera simulation, controller or procedure) for one scenario trial.

Mounting (ours; the papers give no numbers): first paper (UR5) -- the camera 8 cm along the flange's z axis,
no rotation (the paper's R_c^e = I), the sleeve 5 cm below the optical axis; second paper (UR10e) -- the
D405 12 cm out and 5.5 cm above the cup axis, the cup's centre (TCP) 16 cm out of the flange.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import CameraIntrinsics
from ..depth_noise import DepthNoiseModel
from .arm import Arm
from .grasp import PROCEDURES, GraspServo
from .greenhouse import DepthFaults, Greenhouse, Leaf, PlantMotion, greenhouse_from
from .harvest import HARVEST_CONTROLLERS, HarvestServo, make_controller
from .ibvs import HarvestGoal
from .pbvs import rot_x, rot_z, transl
from .scenarios import Scenario, build
from .sim import CameraSim

CONTROLLERS = HARVEST_CONTROLLERS + PROCEDURES
T_FLANGE_CAM = {"ur5": transl([0.0, 0.0, 0.08]), "ur10e": transl([0.0, -0.055, 0.12])}
T_FLANGE_GRIPPER = transl([0.0, 0.0, 0.16])


def default_set(controller: str) -> str:
    """The scenario set a controller is evaluated on: growth-angle for the harvesting controllers, grasp for
    the grasp procedures."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; known: {CONTROLLERS}")
    return "grasp" if controller in PROCEDURES else "growth-angle"


def handeye_error(deg: float, rng: np.random.Generator | None = None) -> np.ndarray:
    """A hand-eye calibration error: rotation by ``deg`` about a random axis perpendicular to the optical axis."""
    if deg == 0:
        return np.eye(4)
    a = 0.0 if rng is None else float(rng.uniform(0, 2 * np.pi))
    R = rot_z(a) @ rot_x(np.radians(deg)) @ rot_z(-a)
    T = np.eye(4)
    T[:3, :3] = R
    return T


@dataclass
class TrialConfig:
    """Everything that varies between evaluations (the scenario varies by trial)."""

    controller: str
    mode: str = "fast"
    perception: str = "estimators"
    noise_scale: float = 1.0
    position_method: str | None = None  # default: cap-mean (harvest), bbox-mean (grasp, the paper's)
    model: str | None = None
    handeye_deg: float = 0.0
    record_truth: bool = False
    decouple: bool = True
    scenario_kw: dict = field(default_factory=dict)
    roi: bool = True  # render mode: render and segment a window around the target (CameraSim)
    detect_every: int = 3  # render mode with a model: the model every k-th frame (10 Hz), tracked between
    threads: int | None = 1  # torch threads while the model runs
    conditions: str | dict = "lab"  # "lab" (the papers') | "greenhouse" | a dict of greenhouse.Greenhouse fields
    arms: dict = field(default_factory=dict, repr=False)  # cache of Arm objects (rtb models are slow to build)

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}; known: {CONTROLLERS}")
        self.greenhouse  # checks conditions

    @property
    def greenhouse(self) -> Greenhouse | None:
        """The greenhouse conditions (None: the lab's)."""
        return greenhouse_from(self.conditions)

    def arm(self, model: str, dt: float = 1.0 / 30.0) -> Arm:
        if model not in self.arms:
            self.arms[model] = Arm(model, T_flange_cam=T_FLANGE_CAM[model], dt=dt)
        a = self.arms[model]
        a.qd = np.zeros(6)
        return a


def make_episode(cfg: TrialConfig, sc: Scenario, seed: int):
    """The episode (HarvestServo or GraspServo) of scenario ``sc`` under ``cfg``."""
    arm = cfg.arm(sc.arm)
    arm.set_camera(sc.T_start)
    intr = CameraIntrinsics.from_model(sc.camera)
    noise = DepthNoiseModel.for_camera(sc.camera, cfg.noise_scale)
    grasping = cfg.controller in PROCEDURES
    method = cfg.position_method or ("bbox-mean" if grasping else "cap-mean")
    region = "box" if grasping and cfg.mode == "render" else "mask"
    rng = np.random.default_rng([int(seed), 7])
    T_err = handeye_error(cfg.handeye_deg, rng)
    gh = cfg.greenhouse
    cam = CameraSim(sc.world, intr, noise, mode=cfg.mode, perception=cfg.perception, position_method=method,
                    position_region=region, model=cfg.model, seed=seed, roi=cfg.roi,
                    detect_every=cfg.detect_every, threads=cfg.threads, T_cam_error=T_err,
                    faults=DepthFaults.of(gh) if gh is not None and cfg.mode == "fast" else None)
    if grasping:
        return GraspServo(arm, cam, cfg.controller, T_flange_gripper=T_FLANGE_GRIPPER, T_cam_error=T_err)
    ctrl = make_controller(cfg.controller, intr, HarvestGoal.centre_of(intr), arm.dt, decouple=cfg.decouple)
    kw = {} if gh is None else {"T_max": gh.time_limit_s}
    return HarvestServo(arm, cam, ctrl, T_cam_error=T_err, record_truth=cfg.record_truth, **kw)


def greenhouse_scenario(sc: Scenario, gh: Greenhouse, seed: int, k: int, horizon_s: float = 30.0) -> Scenario:
    """Put the greenhouse's moving plant and leaf into a scenario (seeded by the trial)."""
    rng = np.random.default_rng([int(seed), int(k), 41])
    c, _ = sc.world.target_base()
    sc.world.motion = PlantMotion.sample(gh, c, rng, horizon_s)
    r = float(np.mean(sc.world.fruit.semi_axes))
    sc.world.leaf = Leaf.sample(gh, c, r, sc.T_start[:3, 3], rng)
    sc.meta.update({"conditions": "greenhouse", "pendulum_m": round(sc.world.motion.length_m, 4),
                    "touches": len(sc.world.motion.swings) - 1, "leaf": sc.world.leaf is not None})
    return sc


def run_trial(cfg: TrialConfig, set_name: str, variant: str, seed: int, k: int):
    """Build and run trial k of a scenario set; returns (scenario, episode, outcome)."""
    gh = cfg.greenhouse
    kw = dict(cfg.scenario_kw)
    if gh is not None and set_name == "growth-angle":  # the trolley stops wherever the row puts it
        kw.setdefault("uv_frac", gh.uv_frac)
        kw.setdefault("depth_range", gh.depth_range_m)
    sc = build(set_name, variant, seed, k, **kw)
    if gh is not None:
        sc = greenhouse_scenario(sc, gh, seed, k)
    ep = make_episode(cfg, sc, seed * 100003 + k)
    return sc, ep, ep.run()
