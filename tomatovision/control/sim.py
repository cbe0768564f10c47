"""The simulated eye-in-hand RGB-D camera: a generated plant placed in the robot's world, seen from the arm.

A :class:`~tomatovision.synth.scene.Scene` is sampled in a reference camera frame {R}; ``T_base_ref`` places it
in the robot base frame. From a camera pose ``T_base_cam`` the scene is moved into the current camera frame
(``T_cam_ref = T_base_cam^-1 T_base_ref``) and then either

* ``mode="render"``: ray-cast by :func:`tomatovision.synth.render.render` (RGB, noisy depth, object ids), the
  target's mask taken from the render's object ids (or a model's prediction) and measured by the estimators;
* ``mode="fast"``: measured from the target's exact ellipsoid with the same intrinsics and depth-noise model
  (:func:`.perception.fast_measurement`); no other object exists for it (no occlusion, no segmentation error).

The scene is rigid: fruits do not swing, leaves do not move. Render mode keeps the world's sun direction; its
background is a plane facing the camera at the distance where the reference background plane meets the
current optical axis (the renderer supports only a fronto-parallel background).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..camera import CameraIntrinsics
from ..frame import RGBDFrame
from ..depth_noise import DepthNoiseModel
from ..synth.scene import Fruit, Part, Scene, Tube
from .arm import rigid_inv
from .perception import FAST_METHODS, Measurement, fast_measurement, frame_measurement

MODES = ("render", "fast")
PERCEPTIONS = ("estimators", "oracle")


def transform_scene(scene: Scene, T: np.ndarray) -> Scene:
    """A copy of ``scene`` with every part moved by the rigid transform T (4x4): p -> R p + t."""
    R, t = T[:3, :3], T[:3, 3]
    out = Scene(background_z=scene.background_z, light=dict(scene.light))
    for f in scene.fruits:
        out.fruits.append(Fruit(f.fruit_id, R @ f.center + t, R @ f.rotation, f.semi_axes, f.fruit_type,
                                f.ripeness, f.albedo, R @ f.peduncle_dir))
    out.tubes = [Tube(tb.kind, tb.points @ R.T + t, tb.radius, tb.albedo, tb.fruit_id) for tb in scene.tubes]
    out.parts = [Part(p.kind, (p.verts @ R.T + t).astype(np.float32), p.faces, p.albedo, p.fruit_id)
                 for p in scene.parts]
    if "direction" in out.light:
        out.light["direction"] = R @ np.asarray(scene.light["direction"], float)
    return out


@dataclass
class World:
    """A scene (in its reference frame) placed in the base frame, with the index of the target fruit."""

    scene: Scene
    T_base_ref: np.ndarray
    target: int

    @property
    def fruit(self) -> Fruit:
        return self.scene.fruits[self.target]

    def target_in(self, T_base_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(centre, rotation) of the target fruit in the camera frame at ``T_base_cam``."""
        T = rigid_inv(T_base_cam) @ self.T_base_ref
        return T[:3, :3] @ self.fruit.center + T[:3, 3], T[:3, :3] @ self.fruit.rotation

    def target_base(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre, rotation) of the target in the base frame."""
        R, t = self.T_base_ref[:3, :3], self.T_base_ref[:3, 3]
        return R @ self.fruit.center + t, R @ self.fruit.rotation

    def scene_in(self, T_base_cam: np.ndarray) -> Scene:
        T = rigid_inv(T_base_cam) @ self.T_base_ref
        sc = transform_scene(self.scene, T)
        # background plane z = background_z of {R}, intersected with the current optical axis
        n = T[:3, :3] @ np.array([0.0, 0.0, 1.0])
        p0 = T[:3, :3] @ np.array([0.0, 0.0, self.scene.background_z]) + T[:3, 3]
        denom = float(n[2])
        z = float(n @ p0) / denom if abs(denom) > 1e-6 else math.inf
        sc.background_z = float(z) if 0.05 < z < 5.0 else 5.0
        return sc


@dataclass
class CameraSim:
    """Eye-in-hand RGB-D camera over a :class:`World`; ``observe(T_base_cam)`` returns a Measurement."""

    world: World
    intrinsics: CameraIntrinsics
    noise: DepthNoiseModel
    mode: str = "fast"
    perception: str = "estimators"
    position_method: str = "cap-mean"
    position_region: str = "mask"
    theta_mode: str = "metric"
    model: str | None = None  # tomatovision.models name for the segmentation (render mode)
    seed: int = 0
    last_frame: RGBDFrame | None = field(default=None, repr=False)
    last_gt_mask: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")
        if self.mode == "fast" and self.perception == "estimators" and self.position_method not in FAST_METHODS:
            raise ValueError(f"fast mode models the position methods {FAST_METHODS}; "
                             f"{self.position_method!r} needs --mode render")
        self.rng = np.random.default_rng([int(self.seed), 104729])
        self._predictor = None
        self._track: tuple[float, float] | None = None
        if self.model is not None:
            try:
                from .. import models
            except ImportError as e:
                raise ValueError(f"--model {self.model!r} needs the tomatovision.models package ({e})") from e
            self._predictor = models.get(self.model)

    def observe(self, T_base_cam: np.ndarray) -> Measurement:
        c, R = self.world.target_in(T_base_cam)
        axes = self.world.fruit.semi_axes
        if self.perception == "oracle" or self.mode == "fast":
            return fast_measurement(c, R, axes, self.intrinsics, self.noise,
                                    None if self.perception == "oracle" else self.rng,
                                    method=self.position_method if self.position_method in FAST_METHODS
                                    else "cap-mean", oracle=self.perception == "oracle")
        return self._observe_render(T_base_cam)

    def _observe_render(self, T_base_cam: np.ndarray) -> Measurement:
        from ..synth.render import render

        sc = self.world.scene_in(T_base_cam)
        r = render(sc, self.intrinsics, self.noise, self.rng)
        frame = RGBDFrame(r.rgb, r.depth, self.intrinsics)
        self.last_frame = frame
        gid = r.objects.index(("fruit", self.world.target))
        gt = r.object_ids == gid
        self.last_gt_mask = gt
        mask = gt if self._predictor is None else self._predicted_mask(frame, gt)
        m = frame_measurement(frame, mask, method=self.position_method, region=self.position_region,
                              theta_mode=self.theta_mode, seed=self.seed)
        if m.ok:
            self._track = (m.u, m.v)
        return m

    def _predicted_mask(self, frame: RGBDFrame, gt: np.ndarray) -> np.ndarray | None:
        """The predicted fruit instance of the target: the best overlap with the true mask on the first frame,
        afterwards the one nearest the tracked centroid."""
        inst = self._predictor.predict(frame)
        best, best_key = None, None
        for i in inst:
            if i.class_name != "fruit":
                continue
            m = i.mask
            if self._track is None:
                iou = float((m & gt).sum()) / max(float((m | gt).sum()), 1.0)
                if iou == 0.0:
                    continue  # not the target
                key = -iou
            else:
                v, u = np.nonzero(m)
                if len(u) == 0:
                    continue
                key = math.hypot(u.mean() - self._track[0], v.mean() - self._track[1])
            if best_key is None or key < best_key:
                best, best_key = m, key
        return best

