"""Scenario sets that mirror the papers' experiments, built on generated plants (synth.styles.sample_scene).

* ``growth-angle`` (hybrid-visual-servo paper, sec. 4.3, Figs. 15-17): a UR5 with a D435 camera; the target
  is made a cherry tomato (semi-axes b = 10-14 mm, a = 1.2-1.45 b) hanging from its calyx with growth angle
  phi = +-30, +-45 or +-60 deg in the start view and theta uniform in +-15 deg (sec. 4.2 used 10 and 15 deg);
  it starts at a random pixel within the central 50 % of the image at centroid depth 0.30-0.50 m (sec. 4.1:
  322 mm). Paper: 100 %, 94.5 %, 89.2 % success, 96.25 % overall, 9.40 s per fruit.
* ``grasp`` (soft-gripper paper, sec. V.B, Table II): a UR10e with a D405; the target is a round tomato of
  radius 24-30 mm (it must fit the 74 mm cup), at 0.35-0.60 m from the home camera, either ``center`` (within
  30 px of the principal point) or ``lateral`` (160-220 px left or right). Paper: L1VA 10/12 and 0/12,
  L2VA and B2VA 12/12 and 12/12.

The target is reshaped and re-oriented by pivoting about its calyx (the point where its peduncle ends), other
fruits that would intersect it are removed, and -- like the papers' laboratory plants, whose targets were in
plain view -- leaves, fruits and stems in front of the target in the start view are removed (for the
growth-angle set also in the view from the operation position and half way there; the grasp set keeps what
lies in front of the target in B2VA's view from below). The start camera
is the scene's reference camera translated (no rotation), so the plant stays upright and the camera level.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..camera import CameraIntrinsics
from ..conventions import axis_from_phi_theta
from ..geometry import quadric_matrix
from ..synth import meshes
from ..synth.scene import Fruit, Scene
from ..synth.styles import sample_scene
from .arm import home_camera_pose
from .pbvs import rot_x, rot_z, transl
from .projection import outline
from .sim import World

SETS = ("growth-angle", "grasp")
GROWTH_ANGLES = (30.0, 45.0, 60.0)
PLACEMENTS = ("center", "lateral")


@dataclass
class Scenario:
    name: str
    world: World
    T_start: np.ndarray  # base-frame camera pose at the start
    arm: str
    camera: str
    meta: dict = field(default_factory=dict)


def _frame_from_axis(axis: np.ndarray) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    r = np.cross(a, ref)
    r /= np.linalg.norm(r)
    return np.stack([a, r, np.cross(a, r)], -1)


def reshape_target(scene: Scene, idx: int, semi_axes, axis: np.ndarray | None = None) -> None:
    """Give fruit ``idx`` new semi-axes (and growth axis), pivoting about its calyx point; rebuilds its calyx."""
    f = scene.fruits[idx]
    calyx = f.calyx_point
    rot = f.rotation if axis is None else _frame_from_axis(np.asarray(axis, float))
    centre = calyx + rot[:, 0] * semi_axes[0]
    scene.fruits[idx] = Fruit(f.fruit_id, centre, rot, tuple(float(s) for s in semi_axes), f.fruit_type,
                              f.ripeness, f.albedo, f.peduncle_dir)
    for p in scene.parts:
        if p.kind == "calyx" and p.fruit_id == f.fruit_id:
            r = semi_axes[1] * 0.55
            p.verts, p.faces = meshes.ellipsoid(calyx - rot[:, 0] * 0.001, rot, (0.0022, r, r), 10)


def _drop_fruits(scene: Scene, ids: set[int]) -> None:
    scene.fruits = [f for f in scene.fruits if f.fruit_id not in ids]
    scene.tubes = [t for t in scene.tubes if t.fruit_id not in ids]
    scene.parts = [p for p in scene.parts if p.fruit_id not in ids]


def clear_target(scene: Scene, target_id: int, intr: CameraIntrinsics, T_cam_ref: np.ndarray,
                 margin_px: float = 10.0) -> None:
    """Remove fruits intersecting the target and everything in front of it in the view T_cam_ref."""
    tgt = next(f for f in scene.fruits if f.fruit_id == target_id)
    gap = 0.003
    hit = {f.fruit_id for f in scene.fruits if f.fruit_id != target_id
           and np.linalg.norm(f.center - tgt.center) < max(f.semi_axes) + max(tgt.semi_axes) + gap}
    _drop_fruits(scene, hit)
    R, t = T_cam_ref[:3, :3], T_cam_ref[:3, 3]
    c = R @ tgt.center + t
    ol = outline(c, quadric_matrix(R @ tgt.rotation, tgt.semi_axes), intr)
    if ol is None:
        return
    minor = np.array([-ol.major[1], ol.major[0]])
    sa, sb = 1.3 * ol.semi[0] + margin_px, 1.3 * ol.semi[1] + margin_px

    def blocks(pts: np.ndarray) -> bool:
        p = pts @ R.T + t
        p = p[(p[:, 2] > 0.01) & (p[:, 2] < c[2])]
        if len(p) == 0:
            return False
        uv = intr.project(p) - ol.center
        return bool(np.any((uv @ ol.major / sa) ** 2 + (uv @ minor / sb) ** 2 <= 1.0))

    front_fruits = set()
    for f in scene.fruits:
        if f.fruit_id != target_id:
            pts = f.center + np.array([[0, 0, 0]] + [list(s * v) for v in np.eye(3) for s in (1, -1)]) \
                @ (f.rotation * np.asarray(f.semi_axes)).T
            if blocks(pts):
                front_fruits.add(f.fruit_id)
    for tb in scene.tubes:
        if tb.fruit_id is not None and tb.fruit_id != target_id and blocks(tb.points):
            front_fruits.add(tb.fruit_id)
    _drop_fruits(scene, front_fruits)
    scene.tubes = [tb for tb in scene.tubes if tb.fruit_id is not None or not blocks(tb.points)]
    scene.parts = [p for p in scene.parts if p.fruit_id == target_id or
                   (p.fruit_id is not None and p.kind == "calyx") or not blocks(p.verts.astype(float))]


def _place(scene: Scene, target_id: int, uv, depth_z: float, intr: CameraIntrinsics,
           arm: str) -> tuple[World, np.ndarray]:
    """World with the target at pixel uv and centre depth z in the home camera (reference camera translated)."""
    idx = next(i for i, f in enumerate(scene.fruits) if f.fruit_id == target_id)
    c_ref = scene.fruits[idx].center
    c_start = depth_z * np.array([(uv[0] - intr.cx) / intr.fx, (uv[1] - intr.cy) / intr.fy, 1.0])
    t = c_ref - c_start
    T_home = home_camera_pose(arm)
    return World(scene, T_home @ transl(-t), idx), T_home


def _clear_operation_view(world: World, T_start: np.ndarray, intr: CameraIntrinsics, camera: str) -> None:
    """Also clear the view from the operation position (and half way there): the paper's targets hung in plain
    view on wires, so objects the camera would meet in front of the target on its way are removed too."""
    from ..depth_noise import DepthNoiseModel
    from .arm import rigid_inv
    from .ibvs import HarvestGoal
    from .pbvs import goal_from_measurement
    from .perception import fast_measurement

    c, R = world.target_in(T_start)
    m = fast_measurement(c, R, world.fruit.semi_axes, intr, DepthNoiseModel.for_camera(camera), None, oracle=True)
    if not m.ok:
        return
    T_rel = goal_from_measurement(m, HarvestGoal.centre_of(intr), intr)
    T_half = np.eye(4)
    T_half[:3, 3] = 0.5 * T_rel[:3, 3]
    tid = world.fruit.fruit_id
    for T in (T_start @ T_half, T_start @ T_rel):
        clear_target(world.scene, tid, intr, rigid_inv(T) @ world.T_base_ref)
        world.target = next(i for i, f in enumerate(world.scene.fruits) if f.fruit_id == tid)


def _pick_target(scene: Scene, rng) -> int:
    """The fruit nearest the view's centre line (the truss the scene is framed on)."""
    d = [math.hypot(f.center[0] / f.center[2], f.center[1] / f.center[2]) for f in scene.fruits]
    return int(np.argmin(d))


def growth_angle_scenario(seed: int, k: int, angle_deg: float, *, theta_max_deg: float = 15.0,
                          depth_range=(0.30, 0.50), uv_frac: float = 0.25, camera: str = "d435",
                          arm: str = "ur5", clear_path: bool = True) -> Scenario:
    """Trial ``k`` of the growth-angle set for growth angle ``angle_deg`` (sign drawn at random);
    ``clear_path=False`` keeps what would come between the camera and the target on the way."""
    rng = np.random.default_rng([int(seed), int(k), int(round(angle_deg * 10)), 31])
    intr = CameraIntrinsics.from_model(camera)
    scene = sample_scene(rng, z_range=(0.25, 0.6))
    while not scene.fruits:  # rare: a scene whose trusses all fell outside the view; draw again (same stream)
        scene = sample_scene(rng, z_range=(0.25, 0.6))
    idx = _pick_target(scene, rng)
    b = rng.uniform(0.010, 0.014)
    axes = (b * rng.uniform(1.2, 1.45), b, b * rng.uniform(0.95, 1.05))
    phi = float(angle_deg) * rng.choice([-1.0, 1.0])
    theta = rng.uniform(-theta_max_deg, theta_max_deg)
    reshape_target(scene, idx, axes, axis_from_phi_theta(phi, theta))
    tid = scene.fruits[idx].fruit_id
    uv = (intr.cx + rng.uniform(-uv_frac, uv_frac) * intr.width,
          intr.cy + rng.uniform(-uv_frac, uv_frac) * intr.height)
    z = rng.uniform(*depth_range)
    c_ref = scene.fruits[idx].center
    c_start = z * np.array([(uv[0] - intr.cx) / intr.fx, (uv[1] - intr.cy) / intr.fy, 1.0])
    clear_target(scene, tid, intr, transl(c_start - c_ref))
    world, T_home = _place(scene, tid, uv, z, intr, arm)
    if clear_path:
        _clear_operation_view(world, T_home, intr, camera)
    return Scenario(f"growth-{int(angle_deg)}", world, T_home, arm, camera,
                    {"set": "growth-angle", "growth_angle_deg": float(angle_deg), "phi0_deg": phi,
                     "theta0_deg": float(theta), "start_depth_m": float(z), "u0_px": float(uv[0]),
                     "v0_px": float(uv[1]), "semi_axes_m": [float(a) for a in axes], "seed": int(seed), "k": int(k)})


def grasp_scenario(seed: int, k: int, placement: str, *, distance_range=(0.35, 0.60), camera: str = "d405",
                   arm: str = "ur10e") -> Scenario:
    """Trial ``k`` of the soft-gripper grasp set, target ``center`` or ``lateral`` in the home view."""
    if placement not in PLACEMENTS:
        raise ValueError(f"placement must be one of {PLACEMENTS}, got {placement!r}")
    rng = np.random.default_rng([int(seed), int(k), 0 if placement == "center" else 1, 37])
    intr = CameraIntrinsics.from_model(camera)
    scene = sample_scene(rng, z_range=(0.3, 0.7))
    while not scene.fruits:  # rare: a scene whose trusses all fell outside the view; draw again (same stream)
        scene = sample_scene(rng, z_range=(0.3, 0.7))
    idx = _pick_target(scene, rng)
    r = rng.uniform(0.024, 0.030)
    reshape_target(scene, idx, (r * rng.uniform(0.95, 1.05), r, r * rng.uniform(0.97, 1.03)))
    tid = scene.fruits[idx].fruit_id
    if placement == "center":
        uv = (intr.cx + rng.uniform(-30, 30), intr.cy + rng.uniform(-30, 30))
    else:
        uv = (intr.cx + rng.choice([-1.0, 1.0]) * rng.uniform(160, 220), intr.cy + rng.uniform(-30, 30))
    dist = rng.uniform(*distance_range)
    ray = np.array([(uv[0] - intr.cx) / intr.fx, (uv[1] - intr.cy) / intr.fy, 1.0])
    z = dist / np.linalg.norm(ray)
    c_ref = scene.fruits[idx].center
    clear_target(scene, tid, intr, transl(z * ray - c_ref))
    world, T_home = _place(scene, tid, uv, z, intr, arm)
    return Scenario(f"grasp-{placement}", world, T_home, arm, camera,
                    {"set": "grasp", "placement": placement, "distance_m": float(dist), "u0_px": float(uv[0]),
                     "v0_px": float(uv[1]), "radius_m": float(r), "seed": int(seed), "k": int(k)})


def scenario_set(name: str, n: int, seed: int, **kw) -> list[tuple[str, int]]:
    """The (variant, k) list of ``n`` trials of a set: angles 30/45/60 or placements center/lateral, cycled."""
    if name not in SETS:
        raise ValueError(f"unknown scenario set {name!r}; known: {SETS}")
    variants = [str(int(a)) for a in GROWTH_ANGLES] if name == "growth-angle" else list(PLACEMENTS)
    return [(variants[i % len(variants)], i) for i in range(int(n))]


def build(name: str, variant: str, seed: int, k: int, **kw) -> Scenario:
    """Trial k of a set; ``kw`` goes to the set's scenario function (e.g. depth_range, clear_path)."""
    if name == "growth-angle":
        return growth_angle_scenario(seed, k, float(variant), **kw)
    if name == "grasp":
        return grasp_scenario(seed, k, variant, **kw)
    raise ValueError(f"unknown scenario set {name!r}; known: {SETS}")


# ---- the standard IBVS test of the literature (Chaumette 1998; Chaumette & Hutchinson 2006; Corke, RVC) ----

def square_target(side: float = 0.2, depth: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """Four corners (4, 3) of a square facing the desired camera at ``depth`` (desired-camera frame), and the
    desired camera pose (identity)."""
    h = side / 2
    return np.array([[-h, -h, depth], [h, -h, depth], [h, h, depth], [-h, h, depth]]), np.eye(4)


def ibvs_literature_starts() -> dict[str, np.ndarray]:
    """Start poses relative to the desired camera: pure translation, combined rotation and translation, and the
    classic failure, a rotation of pi about the optical axis."""
    def pose(t, R):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return T

    return {"translation": pose([0.08, -0.06, -0.25], np.eye(3)),
            "rotation+translation": pose([0.05, 0.04, -0.15], rot_z(math.radians(40)) @ rot_x(math.radians(8))),
            "rotation-pi": pose([0.0, 0.0, 0.0], rot_z(math.pi))}
