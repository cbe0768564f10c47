"""Ray-cast a Scene through a camera with open3d's RaycastingScene (Embree): RGB, metric depth, instance ids.

Shading: Lambert (sun + camera-mounted light) plus Blinn-Phong specular, procedural texture, white balance,
gamma, blur and sensor noise. Depth: exact z plus the camera's noise model (tomatovision/depth_noise.py). Scenes of the
photo style (``scene.light["style"] == "photo"``) take synth/photo.py's cast shadows, backlit leaves,
photographic background and phone camera instead of the background and camera response here.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from ..camera import CameraIntrinsics
from ..depth_noise import DepthNoiseModel
from .scene import Scene

SPECULARITY = {"fruit": 1.0, "calyx": 0.15, "leaf": 0.35, "peduncle": 0.2, "main_stem": 0.2, "clutter": 0.5}


@dataclass
class Render:
    rgb: np.ndarray  # uint8 (H, W, 3)
    depth: np.ndarray  # float32 metres, noisy, 0 = invalid
    depth_clean: np.ndarray  # float32 metres, exact (background plane included)
    object_ids: np.ndarray  # int32 (H, W): index into ``objects``, -1 = background
    objects: list[tuple[str, int]]  # (kind, index in scene.fruits / scene.tubes / scene.parts)


_RAYS: dict[CameraIntrinsics, tuple[np.ndarray, o3d.core.Tensor]] = {}


def _rays(intr: CameraIntrinsics) -> tuple[np.ndarray, o3d.core.Tensor]:
    """Unit ray directions (H, W, 3) float32 and the open3d ray tensor (origin at 0), cached per camera."""
    if intr not in _RAYS:
        d = intr.rays()
        d = (d / np.linalg.norm(d, axis=-1, keepdims=True)).astype(np.float32)
        rays = np.ascontiguousarray(np.concatenate([np.zeros_like(d), d], -1).reshape(-1, 6))
        _RAYS[intr] = (d, o3d.core.Tensor(rays))
    return _RAYS[intr]


# greenhouse background palette (linear RGB): dark foliage, stems and soil; light sky, plastic, glass and concrete
BG_DARK = [(0.06, 0.16, 0.05), (0.10, 0.22, 0.07), (0.16, 0.26, 0.10), (0.12, 0.10, 0.07), (0.05, 0.07, 0.04)]
BG_LIGHT = [(0.65, 0.70, 0.72), (0.55, 0.56, 0.50), (0.40, 0.52, 0.30), (0.35, 0.30, 0.22), (0.75, 0.75, 0.70)]


def _pick(palette, rng) -> np.ndarray:
    c = np.asarray(palette[int(rng.integers(len(palette)))], np.float32)
    return np.clip(c * rng.uniform(0.8, 1.2, 3).astype(np.float32), 0, 1)


def _value_noise(rng, h, w, cells, octaves=3) -> np.ndarray:
    """Smooth multi-octave noise (H, W) float32, about unit variance; built at 1/4 size then upsampled."""
    hs, ws = h // 4, w // 4
    out = np.zeros((hs, ws), np.float32)
    amp = 1.0
    for o in range(octaves):
        g = rng.standard_normal((cells * 2**o + 1, int(cells * 2**o * w / h) + 1), dtype=np.float32)
        out += np.float32(amp) * cv2.resize(g, (ws, hs), interpolation=cv2.INTER_CUBIC)
        amp *= 0.5
    return cv2.resize(out / np.float32(1.75), (w, h), interpolation=cv2.INTER_LINEAR)


class Caster:
    """A scene's meshes in one open3d ``RaycastingScene`` (Embree), built once and cast from any camera pose.

    Built from ``scene`` in its own frame; ``cast`` takes unit ray directions in a camera frame and the camera's
    pose in the scene's frame (``T_scene_cam``, None: the scene is already in the camera frame) and returns the
    hits in the camera frame. Object order (``objects``) is fruits, tubes, parts, as ``render`` numbers them."""

    def __init__(self, scene: Scene):
        from . import meshes

        self.rc = o3d.t.geometry.RaycastingScene()
        self.objects: list[tuple[str, int]] = []
        for i, f in enumerate(scene.fruits):
            self._add(*meshes.ellipsoid(f.center, f.rotation, f.semi_axes, 24), ("fruit", i))
        for i, t in enumerate(scene.tubes):
            self._add(*meshes.tube(t.points, t.radius, 12 if t.kind == "main_stem" else 8), (t.kind, i))
        for i, p in enumerate(scene.parts):
            self._add(p.verts, p.faces, (p.kind, i))

    def _add(self, verts, faces, tag) -> None:
        self.rc.add_triangles(o3d.core.Tensor(np.ascontiguousarray(verts, np.float32)),
                              o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32)))
        self.objects.append(tag)

    def cast(self, dirs: np.ndarray, T_scene_cam: np.ndarray | None = None,
             rays: o3d.core.Tensor | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t_hit (N,), geometry ids (N,) int64, normals (N, 3) in the camera frame) of the unit directions
        ``dirs`` (N, 3) from the camera centre; ``rays``: the ready (N, 6) tensor for an identity pose."""
        if T_scene_cam is None:
            if rays is None:
                rays = o3d.core.Tensor(np.ascontiguousarray(np.concatenate([np.zeros_like(dirs), dirs], -1)))
            hit = self.rc.cast_rays(rays)
            return hit["t_hit"].numpy(), hit["geometry_ids"].numpy().astype(np.int64), \
                hit["primitive_normals"].numpy()
        R = np.asarray(T_scene_cam[:3, :3], np.float32)
        o = np.broadcast_to(np.asarray(T_scene_cam[:3, 3], np.float32), dirs.shape)
        hit = self.rc.cast_rays(o3d.core.Tensor(np.ascontiguousarray(np.concatenate([o, _mul(dirs, R.T)], -1))))
        return hit["t_hit"].numpy(), hit["geometry_ids"].numpy().astype(np.int64), \
            _mul(hit["primitive_normals"].numpy(), R)  # n_cam = R^T n_scene

    def shadows(self, p: np.ndarray, n: np.ndarray, L: np.ndarray, T_scene_cam: np.ndarray | None) -> np.ndarray:
        """synth/photo.py's sun shadows of camera-frame points (p, n) with the toward-light L (camera frame)."""
        from . import photo

        if T_scene_cam is None:
            return photo.shadows(self.rc, p, n, L)
        R = np.asarray(T_scene_cam[:3, :3], np.float32)
        t = np.asarray(T_scene_cam[:3, 3], np.float32)
        return photo.shadows(self.rc, _mul(p, R.T) + t, _mul(n, R.T), R @ L)


def _mul(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """x @ M for x (N, 3), M (3, 3) (einsum: several times faster than matmul for tall float32 arrays)."""
    return np.einsum("ni,ij->nj", x, np.asarray(M, x.dtype))


def render(scene: Scene, intr: CameraIntrinsics, noise: DepthNoiseModel, rng: np.random.Generator, *,
           caster: Caster | None = None, T_scene_cam: np.ndarray | None = None,
           roi: tuple[int, int, int, int] | None = None) -> Render:
    """Ray-cast and shade ``scene`` (camera frame) through ``intr``.

    ``caster``: the scene's meshes already in a :class:`Caster` (built once, e.g. per control trial) in a frame
    where the camera's pose is ``T_scene_cam``; None builds one from ``scene``. ``roi`` = (x0, y0, w, h):
    render only that window of the image (every output array is h x w; pixel (x0, y0) is its (0, 0)); the
    textures and noise are drawn at the window's size, so a window is not a crop of the full render's noise."""
    H, W = intr.height, intr.width
    if caster is None:
        caster = Caster(scene)
    objects = caster.objects
    dirs_full, rays_full = _rays(intr)
    if roi is None:
        h, w = H, W
        dirs = dirs_full
        rays = rays_full if T_scene_cam is None else None
    else:
        x0, y0, w, h = (int(v) for v in roi)
        if not (0 <= x0 and 0 <= y0 and w > 0 and h > 0 and x0 + w <= W and y0 + h <= H):
            raise ValueError(f"roi {roi} is not inside the {W}x{H} image")
        dirs = np.ascontiguousarray(dirs_full[y0:y0 + h, x0:x0 + w])
        rays = None
    t, gid, normals = caster.cast(dirs.reshape(-1, 3), T_scene_cam, rays)
    t = t.reshape(h, w)
    gid = gid.reshape(h, w)
    normals = normals.reshape(h, w, 3)
    is_hit = np.isfinite(t)
    gid = np.where(is_hit, gid, -1).astype(np.int32)
    z = np.where(is_hit, t * dirs[..., 2], 0.0).astype(np.float32)

    # shade only the hit pixels (flat index arrays)
    idx = np.flatnonzero(is_hit)
    g = gid.ravel()[idx]
    dv = dirs.reshape(-1, 3)[idx]
    p = dv * t.ravel()[idx, None]
    n = normals.reshape(-1, 3)[idx]
    obj_albedo = np.array([_albedo_of(scene, k, i) for k, i in objects], np.float32).reshape(-1, 3)
    obj_spec = np.array([SPECULARITY[k] for k, _ in objects], np.float32)
    alb = obj_albedo[g]
    spk = obj_spec[g]
    # smooth analytic normals on the fruits (the mesh is faceted) and calyx-shoulder colour
    nf = len(scene.fruits)
    fsel = g < nf  # fruits are the first objects
    if fsel.any():
        fi = g[fsel]
        centers = np.array([f.center for f in scene.fruits], np.float32)
        quads = np.array([f.quadric() for f in scene.fruits], np.float32)
        axes = np.array([f.axis for f in scene.fruits], np.float32)
        a0 = np.array([f.semi_axes[0] for f in scene.fruits], np.float32)
        unripe = np.array([f.ripeness != "red" for f in scene.fruits], np.float32)
        rel = p[fsel] - centers[fi]
        nn = np.einsum("ni,nij->nj", rel, quads[fi])
        n[fsel] = nn / np.linalg.norm(nn, axis=1, keepdims=True)
        up = -(rel * axes[fi]).sum(1) / a0[fi]
        shoulder = np.clip(up - 0.55, 0, 1)[:, None] * np.array([-0.15, 0.25, -0.02], np.float32)
        alb[fsel] = np.clip(alb[fsel] + shoulder * unripe[fi, None], 0, 1)
    ndv = -(n * dv).sum(1)
    n[ndv < 0] *= -1
    ndv = np.abs(ndv)

    light = scene.light
    tex = _value_noise(rng, h, w, int(rng.integers(6, 24))).ravel()[idx]
    alb *= (1 + 0.10 * tex)[:, None]
    L = np.asarray(light["direction"], np.float32)
    L = -L / np.linalg.norm(L)  # direction toward the light
    ndl = np.clip(n @ L, 0, None)
    half = L[None, :] - dv
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    ndh = np.clip((n * half).sum(1), 0, None)
    spec_hit = spk * light["specular"] * np.exp(light["shininess"] * np.log(np.maximum(ndh, 1e-6)))
    photo_style = light.get("style") == "photo"
    if photo_style:  # synth/photo.py: cast shadows, leaves glowing when lit from behind, leaf texture
        from . import photo

        lit = ndl > 0
        shadow = np.zeros(len(ndl), np.float32)
        shadow[lit] = caster.shadows(p[lit], n[lit], L, T_scene_cam)
        ndl = ndl * (1 - (1 - np.float32(light["shadow_floor"])) * shadow)
        spec_hit = spec_hit * (1 - shadow)
        leaf = np.array([k == "leaf" for k, _ in objects], bool)[g]
        through = np.clip(-(n @ L), 0, None) * leaf * np.float32(0.45 * light["diffuse"])
        alb *= (1 + 0.2 * _value_noise(rng, h, w, int(rng.integers(40, 90)), 2).ravel()[idx] * leaf)[:, None]
    shade = light["ambient"] + light["diffuse"] * ndl + light["camera_light"] * ndv

    if photo_style:
        lin = photo.background(rng, h, w).reshape(-1, 3)
        lin[idx] = alb * shade[:, None] + spec_hit[:, None] + alb * np.float32([1.3, 1.35, 0.6]) * through[:, None]
        lin = lin.reshape(h, w, 3)
        z_clean = z.copy()
        z_clean[~is_hit] = scene.background_z
        fz = z[(gid >= 0) & (gid < nf)] if nf else z[is_hit]
        rgb = photo.camera_response(lin, z_clean, float(np.median(fz)) if fz.size else 0.5, rng)
        spec = np.zeros(h * w, np.float32)
        spec[idx] = spec_hit
        cos_inc = np.ones(h * w, np.float32)
        cos_inc[idx] = ndv
        depth = _noisy_depth(z_clean, lin.mean(-1), spec.reshape(h, w), cos_inc.reshape(h, w), noise, rng)
        return Render(rgb, depth, z_clean, gid, objects)

    # background: out-of-focus greenhouse texture on a plane
    bgt = _value_noise(rng, h // 4, w // 4, int(rng.integers(3, 10)), 4)
    bg_col = _pick(BG_DARK, rng)
    bg_alt = _pick(BG_LIGHT, rng)
    mix = np.clip(0.2 + 0.5 * bgt * np.float32(rng.uniform(0.5, 1.5)), 0, 1)[..., None]
    bg_small = (bg_col * (1 - mix) + bg_alt * mix) * np.float32(rng.uniform(0.25, 0.85))
    for _ in range(int(rng.integers(0, 6))):  # far stems, wires and foliage of the next rows
        x0 = int(rng.integers(0, bg_small.shape[1]))
        col = tuple(float(c) for c in _pick(BG_DARK, rng) * rng.uniform(0.5, 1.2))
        cv2.line(bg_small, (x0, 0), (x0 + int(rng.integers(-15, 16)), bg_small.shape[0]), col,
                 int(rng.integers(1, 4)))
    for _ in range(int(rng.integers(0, 12))):
        c = (int(rng.integers(0, bg_small.shape[1])), int(rng.integers(0, bg_small.shape[0])))
        col = tuple(float(v) for v in _pick(BG_DARK + BG_LIGHT, rng))
        cv2.ellipse(bg_small, c, (int(rng.integers(3, 14)), int(rng.integers(2, 7))), float(rng.uniform(0, 180)),
                    0, 360, col, -1)
    bg_small = cv2.GaussianBlur(bg_small, (0, 0), float(rng.uniform(0.8, 2.5)))
    lin = cv2.resize(bg_small, (w, h), interpolation=cv2.INTER_LINEAR).reshape(-1, 3)
    lin[idx] = alb * shade[:, None] + spec_hit[:, None]
    lin = lin.reshape(h, w, 3)
    spec = np.zeros(h * w, np.float32)
    spec[idx] = spec_hit
    cos_inc = np.ones(h * w, np.float32)
    cos_inc[idx] = ndv
    z_clean = z.copy()
    z_clean[~is_hit] = scene.background_z

    # camera response: white balance, exposure, gamma, blur, noise
    wb = rng.uniform(0.85, 1.15, 3).astype(np.float32)
    gain = (wb * np.float32(rng.uniform(0.75, 1.3))).astype(np.float32)
    img = cv2.pow(np.clip(lin * gain, 0, 1).astype(np.float32), 1 / 2.2)
    img = np.clip((img - np.float32(0.45)) * np.float32(rng.uniform(0.95, 1.45)) + np.float32(0.45), 0, 1)
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)  # colour variation: hue shift, saturation scale
    hsv[..., 0] = (hsv[..., 0] + np.float32(rng.uniform(-8, 8))) % 360
    hsv[..., 1] = np.clip(hsv[..., 1] * np.float32(rng.uniform(0.7, 1.25)), 0, 1)
    img = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    sigma = rng.uniform(0, 1.1)
    if sigma > 0.3:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    if rng.random() < 0.2:  # motion blur of a moving arm
        n = int(rng.integers(3, 10))
        k = np.zeros((n, n), np.float32)
        k[n // 2] = 1.0 / n
        rot = cv2.getRotationMatrix2D(((n - 1) / 2, (n - 1) / 2), float(rng.uniform(0, 180)), 1.0)
        k = cv2.warpAffine(k, rot, (n, n))
        img = cv2.filter2D(img, -1, k / max(k.sum(), 1e-6))
    cv2.setRNGSeed(int(rng.integers(2**31)))  # cv2's fast Gaussian noise, seeded from the frame's generator
    grain = np.empty(img.shape, np.float32)
    cv2.randn(grain, 0.0, float(rng.uniform(1, 5)))
    rgb = np.clip(img * np.float32(255) + grain, 0, 255).astype(np.uint8)

    depth = _noisy_depth(z_clean, lin.mean(-1), spec.reshape(h, w), cos_inc.reshape(h, w), noise, rng)
    return Render(rgb, depth, z_clean, gid, objects)


def _albedo_of(scene: Scene, kind: str, i: int) -> np.ndarray:
    if kind == "fruit":
        return scene.fruits[i].albedo
    if kind in ("peduncle", "main_stem"):
        return scene.tubes[i].albedo
    return scene.parts[i].albedo


def _noisy_depth(z: np.ndarray, intensity, spec, cos_inc, noise: DepthNoiseModel, rng) -> np.ndarray:
    """Apply the stereo noise model: z^2 RMS noise, holes (dark, specular, grazing, out of range), flying pixels."""
    d = z.astype(np.float32).copy()
    if noise.ideal:
        return d
    holes = (intensity < noise.dark_threshold) | (spec > noise.specular_threshold) | (cos_inc < noise.grazing_cos)
    holes |= (d < noise.min_z) | (d > noise.max_z)
    # flying pixels at depth discontinuities: a mix of the two sides
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    hi, lo = cv2.dilate(d, cross), cv2.erode(d, cross)
    far = np.where(hi - d > d - lo, hi, lo)  # the 4-neighbour farthest in depth
    edge = np.abs(far - d) > 0.02
    fly = edge & (rng.random(d.shape, dtype=np.float32) < noise.flying_prob)
    mixw = np.float32(0.2) + np.float32(0.6) * rng.random(d.shape, dtype=np.float32)
    d = np.where(fly, d * (1 - mixw) + far * mixw, d)
    k = np.float32(noise.subpixel_px / (noise.fx * noise.baseline_m))
    gauss = np.empty(d.shape, np.float32)
    cv2.setRNGSeed(int(rng.integers(2**31)))
    cv2.randn(gauss, 0.0, 1.0)
    d = d + gauss * (d * d * k)
    d[holes] = 0
    return d
