"""The simulated eye-in-hand RGB-D camera: a generated plant placed in the robot's world, seen from the arm.

A :class:`~tomatovision.synth.scene.Scene` is sampled in a reference camera frame {R}; ``T_base_ref`` places it
in the robot base frame. From a camera pose ``T_base_cam`` the scene is moved into the current camera frame
(``T_cam_ref = T_base_cam^-1 T_base_ref``) and then either

* ``mode="render"``: ray-cast by :func:`tomatovision.synth.render.render` (RGB, noisy depth, object ids), the
  target's mask taken from the render's object ids (or a model's prediction) and measured by the estimators;
* ``mode="fast"``: measured from the target's exact ellipsoid with the same intrinsics and depth-noise model
  (:func:`.perception.fast_measurement`); no other object exists for it (no occlusion, no segmentation error).

Under the lab conditions the scene is rigid: fruits do not swing, leaves do not move. With ``World.motion``
(:mod:`.greenhouse`) the plant swings about a pivot above the target (``World.pose()`` at the episode's time
``World.t``) and ``World.leaf`` sways in front of it, hiding what lies behind it in both modes. Render mode keeps the world's sun direction; its
background is a plane facing the camera at the distance where the reference background plane meets the
current optical axis (the renderer supports only a fronto-parallel background).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..camera import CameraIntrinsics
from ..frame import RGBDFrame
from ..depth_noise import DepthNoiseModel
from ..synth.scene import Fruit, Part, Scene, Tube
from .arm import rigid_inv
from .perception import FAST_METHODS, Measurement, fast_measurement, frame_measurement
from .tracking import (cached_model, detector_scale, ego_homography, iou, mask_box, roi_around, torch_threads,
                       touches_inner_edge, warp_box, warp_mask)

MODES = ("render", "fast")
TRACK_MIN_IOU = 0.3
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
    T_base_ref: np.ndarray  # the plant at rest
    target: int
    motion: object | None = None  # greenhouse.PlantMotion: the plant's swing (None: rigid, still)
    leaf: object | None = None  # greenhouse.Leaf: a swaying leaflet in front of the target
    t: float = 0.0  # the episode's time (s), set by the episode before it observes
    _pose: tuple = field(default=(None, None), repr=False)

    @property
    def fruit(self) -> Fruit:
        return self.scene.fruits[self.target]

    def pose(self, t: float | None = None) -> np.ndarray:
        """The plant's pose (base from {R}) at time ``t`` (default: ``self.t``)."""
        t = self.t if t is None else float(t)
        if self.motion is None:
            return self.T_base_ref
        if self._pose[0] != t:
            self._pose = (t, self.motion.pose(t) @ self.T_base_ref)
        return self._pose[1]

    def target_in(self, T_base_cam: np.ndarray, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(centre, rotation) of the target fruit in the camera frame at ``T_base_cam`` (at time ``t``)."""
        T = rigid_inv(T_base_cam) @ self.pose(t)
        return T[:3, :3] @ self.fruit.center + T[:3, 3], T[:3, :3] @ self.fruit.rotation

    def target_base(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(centre, rotation) of the target in the base frame (at time ``t``)."""
        P = self.pose(t)
        R, p = P[:3, :3], P[:3, 3]
        return R @ self.fruit.center + p, R @ self.fruit.rotation

    def leaf_in(self, T_base_cam: np.ndarray):
        """The leaf disc (centre, normal, radius) in the camera frame now, or None."""
        return None if self.leaf is None else self.leaf.in_camera(T_base_cam, self.t)

    def scene_in(self, T_base_cam: np.ndarray) -> Scene:
        T = rigid_inv(T_base_cam) @ self.pose()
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
    """Eye-in-hand RGB-D camera over a :class:`World`; ``observe(T_base_cam)`` returns a Measurement.

    Render mode (see :mod:`.tracking`): the scene's meshes are put in one ray-casting scene per trial (built on
    the first frame, cast from each camera pose); with ``roi`` each frame renders only a window around the
    target -- with ground-truth masks the window of the target's silhouette (the masks and the estimators'
    readings are those of a full frame), with a model the window around the tracked target, at least
    ``tracking.ROI_MIN_PX`` wide; a mask that reaches an inner edge of its window is rendered again in a window
    twice the size, then the full frame. With ``model`` the first frame is the full image (the target is the
    predicted instance overlapping the true target), the model runs every ``detect_every``-th frame on the
    window (on every frame while it misses the target; on the full frame after ``detect_every`` + 3 misses in a
    row) and between runs the last detected mask is carried by the camera's motion (:func:`.tracking.warp_mask`);
    ``threads``: torch's threads while the model runs. ``stats`` counts frames, model runs and seconds spent."""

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
    roi: bool = True
    detect_every: int = 3
    threads: int | None = 1
    T_cam_error: np.ndarray | None = field(default=None, repr=False)  # believed hand-eye offset (tracker)
    faults: object | None = None  # greenhouse.DepthFaults: fast mode's depth holes, glare, mixed pixels
    last_frame: RGBDFrame | None = field(default=None, repr=False)  # the last rendered window (its intrinsics)
    last_gt_mask: np.ndarray | None = field(default=None, repr=False)
    last_roi: tuple[int, int, int, int] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")
        if self.mode == "fast" and self.perception == "estimators" and self.position_method not in FAST_METHODS:
            raise ValueError(f"fast mode models the position methods {FAST_METHODS}; "
                             f"{self.position_method!r} needs --mode render")
        if int(self.detect_every) < 1:
            raise ValueError(f"detect_every must be >= 1, got {self.detect_every!r}")
        self.rng = np.random.default_rng([int(self.seed), 104729])
        self._predictor = None
        self._caster = None
        self._trk: dict | None = None  # the last detection: mask (its window), offset, box, pose, depth
        self._k = 0
        self._last_det = -10**9
        self._misses = 0
        self.stats = {"frames": 0, "pixels": 0, "model_runs": 0, "full_frames": 0, "rerenders": 0,
                      "render_s": 0.0, "model_s": 0.0, "estimate_s": 0.0}
        if self.model is not None:
            try:
                self._predictor = cached_model(self.model)
            except ImportError as e:
                raise ValueError(f"--model {self.model!r} needs the tomatovision.models package ({e})") from e

    def observe(self, T_base_cam: np.ndarray) -> Measurement:
        c, R = self.world.target_in(T_base_cam)
        axes = self.world.fruit.semi_axes
        if self.perception == "oracle" or self.mode == "fast":
            oracle = self.perception == "oracle"
            if not oracle and self.faults is not None and self.faults.glare(self.rng):
                return Measurement(False, "no valid depth on the target (glare)", source="fast")
            return fast_measurement(c, R, axes, self.intrinsics, self.noise, None if oracle else self.rng,
                                    method=self.position_method if self.position_method in FAST_METHODS
                                    else "cap-mean", oracle=oracle,
                                    leaf=None if oracle else self.world.leaf_in(T_base_cam), faults=self.faults)
        return self._observe_render(T_base_cam)

    # ---- render mode -------------------------------------------------------------------------------------
    @property
    def _size(self) -> tuple[int, int]:
        return self.intrinsics.width, self.intrinsics.height

    def _render(self, sc: Scene, T_ref_cam: np.ndarray, roi) -> tuple[object, RGBDFrame]:
        from ..synth.render import render

        t0 = time.perf_counter()
        W, H = self._size
        x0, y0, w, h = roi
        full = (w, h) == (W, H)
        r = render(sc, self.intrinsics, self.noise, self.rng, caster=self._caster, T_scene_cam=T_ref_cam,
                   roi=None if full else roi)
        intr = self.intrinsics if full else replace(self.intrinsics, cx=self.intrinsics.cx - x0,
                                                    cy=self.intrinsics.cy - y0, width=w, height=h)
        gt = r.object_ids == self._gid
        if self.world.leaf is not None:
            _leaf_over(r, gt, self.world.leaf_in(self.world.pose() @ T_ref_cam), intr)
        frame = RGBDFrame(r.rgb, r.depth, intr)
        self.last_frame, self.last_roi = frame, tuple(roi)
        self.last_gt_mask = gt
        st = self.stats
        st["render_s"] += time.perf_counter() - t0
        st["pixels"] += w * h
        st["full_frames"] += int(full)
        return gt, frame

    def _silhouette_roi(self, T_base_cam: np.ndarray) -> tuple[int, int, int, int]:
        """The window of the target's true silhouette (ground-truth masks), a quarter of its size around it."""
        from ..geometry import quadric_matrix
        from .projection import outline

        W, H = self._size
        c, R = self.world.target_in(T_base_cam)
        ol = outline(c, quadric_matrix(R, self.world.fruit.semi_axes), self.intrinsics) if c[2] > 0 else None
        box = None if ol is None else _clip_box(ol.bbox(), W, H)
        if box is None:
            return (0, 0, W, H)
        return roi_around(box, (W, H), margin=0.25, min_px=64)

    def _observe_render(self, T_base_cam: np.ndarray) -> Measurement:
        from ..synth.render import Caster

        if self._caster is None:  # the plant's meshes, once per trial, in the scene's own frame {R}
            self._caster = Caster(self.world.scene)
            self._gid = self._caster.objects.index(("fruit", self.world.target))
        self.stats["frames"] += 1
        T_ref_cam = rigid_inv(self.world.pose()) @ T_base_cam
        sc = self.world.scene_in(T_base_cam)  # shading and background in the camera frame
        W, H = self._size
        if self._predictor is None:
            roi = self._silhouette_roi(T_base_cam) if self.roi else (0, 0, W, H)
            while True:
                gt, frame = self._render(sc, T_ref_cam, roi)
                if not touches_inner_edge(gt, roi, (W, H)):
                    break
                roi = self._grow(roi)
            mask = gt
        else:
            mask, frame, roi = self._model_mask(sc, T_ref_cam, T_base_cam @ self._T_err)
        t0 = time.perf_counter()
        m = frame_measurement(frame, mask, method=self.position_method, region=self.position_region,
                              theta_mode=self.theta_mode, seed=self.seed)
        self.stats["estimate_s"] += time.perf_counter() - t0
        if self._predictor is not None and self._trk is not None and self._trk.get("fresh"):
            self._trk["fresh"] = False
            if m.ok and m.center is not None:
                self._trk["depth"] = float(m.center[2])
        return _to_image(m, roi, mask, (W, H))

    def _grow(self, roi):
        """The next window for a mask that reached an inner edge of ``roi``: twice the size, then the image."""
        self.stats["rerenders"] += 1
        W, H = self._size
        big = roi_around(roi, (W, H), margin=0.0, scale=2.0)
        return (0, 0, W, H) if big[2] * big[3] >= 0.5 * W * H else big

    @property
    def _T_err(self) -> np.ndarray:
        return np.eye(4) if self.T_cam_error is None else np.asarray(self.T_cam_error, float)

    def _model_mask(self, sc: Scene, T_ref_cam: np.ndarray, T_bel: np.ndarray):
        """(mask, frame, window) of the target from the model, or carried from its last detection."""
        W, H = self._size
        k = self._k
        self._k += 1
        trk = self._trk
        Hm = None
        if trk is None:
            roi, detect = (0, 0, W, H), True
        else:
            Hm = ego_homography(self.intrinsics.K, trk["T"], T_bel, trk["depth"])
            box = _clip_box(warp_box(Hm, trk["box"]), W, H)
            far = self._misses > self.detect_every + 3
            roi = (0, 0, W, H) if (far or box is None or not self.roi) else roi_around(box, (W, H))
            detect = self._misses > 0 or k - self._last_det >= self.detect_every
        while True:
            gt, frame = self._render(sc, T_ref_cam, roi)
            pred = None if Hm is None else warp_mask(trk["mask"], trk["offset"], Hm, roi)
            if not detect:
                return (pred if pred is not None and pred.any() else None), frame, roi
            mask = self._detect(frame, gt if trk is None else pred, first=trk is None)
            if mask is None or not touches_inner_edge(mask, roi, (W, H)):
                break
            roi = self._grow(roi)
        if mask is None:
            self._misses += 1
            return None, frame, roi
        self._misses, self._last_det = 0, k
        dep = frame.depth[mask]
        dep = dep[dep > 0]
        depth = float(np.median(dep)) if len(dep) else (trk["depth"] if trk is not None else 0.4)
        self._trk = {"mask": mask, "offset": (roi[0], roi[1]), "box": mask_box(mask, (roi[0], roi[1])),
                     "T": T_bel.copy(), "depth": depth, "fresh": True}
        return mask, frame, roi

    def _detect(self, frame: RGBDFrame, ref: np.ndarray | None, *, first: bool) -> np.ndarray | None:
        """The model's fruit instance (at or above its operating threshold) overlapping ``ref`` most: the true
        target's mask on the first frame, afterwards the mask carried from the last detection, which it must
        overlap by more than ``TRACK_MIN_IOU`` (else the target counts as not detected: no jump to a neighbour)."""
        if ref is None or not ref.any():
            return None
        t0 = time.perf_counter()
        with torch_threads(self.threads), detector_scale(self._predictor, frame.depth.shape,
                                                         (self.intrinsics.height, self.intrinsics.width)):
            inst = self._predictor.predict(frame)
        self.stats["model_s"] += time.perf_counter() - t0
        self.stats["model_runs"] += 1
        thr = float(getattr(self._predictor, "score_threshold", 0.0) or 0.0)
        best, best_iou = None, 0.0 if first else TRACK_MIN_IOU
        for i in inst:
            if i.class_name != "fruit" or (i.score is not None and i.score < thr):
                continue
            m = i.mask
            o = iou(m, ref)
            if o > best_iou:
                best, best_iou = m, o
        return best


LEAF_RGB = np.array([62, 104, 38], np.uint8)  # a tomato leaflet's green in the renderer's sRGB


def _leaf_over(r, gt: np.ndarray, leaf_cam, intr: CameraIntrinsics) -> None:
    """Draw the greenhouse leaf disc over a render (window intrinsics): its pixels take the leaf's depth and
    colour and leave the target's mask."""
    from .greenhouse import leaf_depth

    h, w = gt.shape
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1).reshape(-1, 3)
    zl = leaf_depth(d, leaf_cam).reshape(h, w)
    hit = zl < r.depth_clean
    if hit.any():
        r.depth[hit] = zl[hit].astype(r.depth.dtype)
        r.rgb[hit] = LEAF_RGB
        gt[hit] = False


def _clip_box(box, W: int, H: int):
    """(x, y, w, h) clipped to the image; None when nothing of it is inside."""
    x, y, w, h = box
    x1, y1 = min(x + w, W), min(y + h, H)
    x, y = max(x, 0.0), max(y, 0.0)
    if x1 <= x or y1 <= y:
        return None
    return x, y, x1 - x, y1 - y


def _to_image(m: Measurement, roi, mask, size) -> Measurement:
    """A measurement made on a window, in full-image pixels; truncated only where the mask meets the image's
    border."""
    x0, y0, w, h = roi
    W, H = size
    if (w, h) == (W, H) or not m.ok:
        return m
    m.u += x0
    m.v += y0
    if m.p1 is not None:
        m.p1 = (m.p1[0] + x0, m.p1[1] + y0)
    if m.p2 is not None:
        m.p2 = (m.p2[0] + x0, m.p2[1] + y0)
    mk = np.asarray(mask, bool)
    m.truncated = bool((x0 == 0 and mk[:, 0].any()) or (y0 == 0 and mk[0].any())
                       or (x0 + w == W and mk[:, -1].any()) or (y0 + h == H and mk[-1].any()))
    return m
