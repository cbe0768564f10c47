"""The ``photo`` generator style: scenes and camera effects that make synthetic frames look like phone photos of
greenhouse trusses (issue 13, sim-to-real). Each change and why (docs/realism.md has the table):

- trusses of 8-19 fruits packed around the rachis, 1-3 trusses, a neighbouring plant's stem: real close-ups
  show about 19 fruits, touching and overlapping;
- wider distances (the card's z-range) on a 1024 x 768 camera: fruits from about 15 to 250 px;
- serrated, larger and more leaves, some near the lens (out of focus), leaves lit from behind glow;
- clutter that is not labelled: support twine, heating pipes, clips;
- hard light: the sun from any side with cast shadows (a second ray cast toward the sun), backlight, glare
  (bloom around over-exposed pixels);
- photographic backgrounds: out-of-focus foliage, glass roof and steel structure instead of value noise;
- a phone camera: auto exposure, colour temperature, a filmic tone curve, saturation boost, depth-of-field blur,
  vignetting, sharpening, luma and chroma noise, JPEG compression (quality 55-95).

The ``v1`` style (tomato-synth-v1 and the other cards) never reaches this module: their bytes are unchanged.
"""
from __future__ import annotations

import cv2
import numpy as np

from . import meshes
from .scene import LeafRecipe, Part, Scene, Tube, _jitter, _truss, _unit, leaves

TRUSS_FRUITS = (10, 21)  # fruits drawn per truss (numpy's upper bound is exclusive)
JPEG_QUALITY = (55, 96)


def serrated_leaflet(rng, origin, direction, normal, length, width, curl):
    """A leaflet mesh with a serrated, slightly asymmetric outline (tomato leaflets are toothed and lobed)."""
    v, f = meshes.leaflet(origin, direction, normal, length, width, curl, n=16)
    n = 16
    teeth = rng.uniform(4, 9)
    s = np.linspace(0, 1, n)
    for row, side in ((0, -1.0), (2, 1.0)):
        amp = 1.0 + 0.18 * np.sin(2 * np.pi * teeth * s + rng.uniform(0, 6)) + rng.uniform(-0.15, 0.15)
        mid = v[n:2 * n]
        v[row * n:(row + 1) * n] = mid + (v[row * n:(row + 1) * n] - mid) * amp[:, None].astype(np.float32)
    return v, f


LEAVES_PHOTO = LeafRecipe((6, 19), 0.4, (0.35, 0.95), 0.4, 0.7, (0.12, 0.28, 0.07), 0.35, (3, 8), 0.05, 0.6,
                          (0.05, 0.14), (0.25, 0.42), 0.6, make=serrated_leaflet)


def sample_photo_scene(rng: np.random.Generator, z_range=(0.2, 1.4)) -> Scene:
    """A close-up of one to three trusses of 8-19 fruits each, leaves, clutter and a hard light (module doc)."""
    sc = Scene()
    sc.light["ripeness_p"] = rng.dirichlet([1.5, 1, 1.5])
    zc = float(np.exp(rng.uniform(np.log(z_range[0] + 0.05), np.log(z_range[1] - 0.08))))  # close-ups common
    half_w = 0.6 * zc  # half width of the view at that depth (about 63 deg HFOV)
    focus = np.array([rng.uniform(-0.3, 0.3) * half_w, rng.uniform(-0.2, 0.35) * half_w, zc])
    stem_albedo = _jitter((0.28, 0.42, 0.16), rng, 0.2)
    ped_albedo = _jitter((0.33, 0.50, 0.18), rng, 0.2)
    stem_z = zc + rng.uniform(0.06, 0.14)
    stem_x = focus[0] + rng.choice([-1, 1]) * rng.uniform(0.05, 0.2)
    n_truss = int(rng.choice([1, 2, 3], p=[0.3, 0.45, 0.25]))
    foci = [focus] + [focus + np.array([rng.normal() * 0.1, rng.choice([-1, 1]) * rng.uniform(0.1, 0.22),
                                        rng.normal() * 0.04]) for _ in range(n_truss - 1)]
    for fc in foci:
        _truss(sc, rng, fc, *z_range, stem_x, stem_z, int(rng.integers(*TRUSS_FRUITS)), ped_albedo, stem_albedo,
               tries=12, spread=0.03)
    for x in [stem_x] + ([stem_x + rng.choice([-1, 1]) * rng.uniform(0.25, 0.5)] if rng.random() < 0.5 else []):
        ys = np.linspace(-1.5 * zc - 0.3, 1.5 * zc + 0.3, 40)
        wob = rng.uniform(0.005, 0.04)
        z0 = stem_z + (0.0 if x == stem_x else rng.uniform(0.0, 0.3))
        pts = np.stack([x + wob * np.sin(ys * rng.uniform(3, 8) + rng.uniform(0, 6)), ys,
                        z0 + 0.3 * wob * np.cos(ys * 5)], -1)
        sc.tubes.append(Tube("main_stem", pts, float(rng.uniform(0.005, 0.011)), stem_albedo))

    for f in sc.fruits:  # calyces: star-like sepals, darker or drier than in v1
        r = f.semi_axes[1] * rng.uniform(0.45, 0.8)
        v, fc = meshes.ellipsoid(f.calyx_point - f.axis * 0.001, f.rotation, (0.0022, r, r), 10)
        sc.parts.append(Part("calyx", v, fc, _jitter((0.20, 0.36, 0.10), rng, 0.3), f.fruit_id))

    leaves(sc, rng, focus, half_w, zc, LEAVES_PHOTO)  # bigger, serrated, more of them, some near the lens

    for _ in range(int(rng.integers(0, 4))):  # support twine: thin, pale, nearly vertical, not labelled
        x = focus[0] + rng.normal() * half_w
        zt = zc + rng.uniform(-0.1, 0.3)
        pts = np.array([[x, -2.0 * zc, zt], [x + rng.normal() * 0.05, 2.0 * zc, zt + rng.normal() * 0.05]])
        v, fc = meshes.tube(meshes.catmull_rom(pts, 8), float(rng.uniform(0.0008, 0.002)), 6)
        sc.parts.append(Part("clutter", v, fc, _jitter((0.75, 0.70, 0.55), rng, 0.2)))
    if rng.random() < 0.4:  # heating pipes low in the view
        y = rng.uniform(0.5, 1.2) * half_w
        for k in range(int(rng.integers(1, 3))):
            zp = zc + rng.uniform(0.2, 0.8)
            pts = np.array([[-3.0 * zp, y + 0.12 * k, zp], [3.0 * zp, y + 0.12 * k, zp]])
            v, fc = meshes.tube(np.linspace(pts[0], pts[1], 8), 0.025, 16)
            sc.parts.append(Part("clutter", v, fc, _jitter((0.70, 0.70, 0.68), rng, 0.1)))

    sc.background_z = float(stem_z + rng.uniform(0.3, 2.0))
    backlit = rng.random() < 0.3
    d = [rng.uniform(-1, 1), rng.uniform(-1.2, 0.4), rng.uniform(0.2, 1.0) * (-1.0 if backlit else rng.choice([-1, 1]))]
    sc.light.update(direction=_unit(d), ambient=float(rng.uniform(0.08, 0.35)), diffuse=float(rng.uniform(0.6, 1.6)),
                    specular=float(rng.uniform(0.2, 0.9)), shininess=float(rng.uniform(15, 90)),
                    camera_light=float(rng.uniform(0.0, 0.25)), shadows=True, backlit=bool(backlit),
                    shadow_floor=float(rng.uniform(0.05, 0.35)), style="photo")
    return sc


def shadows(rc, p: np.ndarray, n: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Whether each surface point (p, normal n) is hidden from the sun (toward-light unit L): one ray per point
    from just above the surface."""
    import open3d as o3d

    origin = (p + n * np.float32(0.002)).astype(np.float32)
    rays = np.concatenate([origin, np.broadcast_to(L.astype(np.float32), origin.shape)], 1)
    hit = rc.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays)))
    return np.isfinite(hit["t_hit"].numpy())


def background(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """(H, W, 3) linear RGB: an out-of-focus greenhouse (bright glass roof or sky through foliage, leaves of the
    next rows at many sizes, steel structure and pipes, a few bright bokeh discs)."""
    hs, ws = h // 4, w // 4
    yy = np.linspace(0, 1, hs, dtype=np.float32)[:, None, None]
    sky = np.array([0.70, 0.76, 0.80], np.float32) * np.float32(rng.uniform(0.2, 1.8))
    ground = np.array([0.06, 0.10, 0.04], np.float32) * np.float32(rng.uniform(0.5, 2.0))
    horizon = rng.uniform(0.2, 0.9)
    t = np.clip((yy - horizon + 0.3) / 0.6, 0, 1)
    img = np.ascontiguousarray(np.broadcast_to(sky * (1 - t) + ground * t, (hs, ws, 3)))
    for _ in range(int(rng.integers(0, 5))):  # steel structure: verticals and a roof bar
        col = tuple(float(c) for c in np.array([0.8, 0.8, 0.78]) * rng.uniform(0.3, 1.2))
        if rng.random() < 0.7:
            x0 = int(rng.integers(0, ws))
            cv2.line(img, (x0, 0), (x0 + int(rng.integers(-8, 9)), hs), col, int(rng.integers(1, 4)))
        else:
            y0 = int(rng.integers(0, hs // 2))
            cv2.line(img, (0, y0), (ws, y0 + int(rng.integers(-10, 11))), col, int(rng.integers(1, 4)))
    density = rng.uniform(0.4, 1.0)  # how much of the roof the next rows' foliage hides
    for _ in range(int(80 + 420 * density)):
        c = (int(rng.integers(-10, ws + 10)), int(rng.integers(-10, hs + 10)))
        g = rng.uniform(0.02, 0.30)
        col = (float(g * rng.uniform(0.25, 0.75)), float(g), float(g * rng.uniform(0.1, 0.5)))
        ax = (int(rng.integers(2, 30)), int(rng.integers(1, 12)))
        cv2.ellipse(img, c, ax, float(rng.uniform(0, 180)), 0, 360, col, -1)
    for _ in range(int(rng.integers(0, 10))):  # sun through the canopy
        c = (int(rng.integers(0, ws)), int(rng.integers(0, hs)))
        cv2.circle(img, c, int(rng.integers(1, 6)), tuple(float(v) for v in np.full(3, rng.uniform(0.8, 2.5))), -1)
    img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(1.0, 4.0)))
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR)


def _aces(x: np.ndarray) -> np.ndarray:
    """The ACES filmic tone curve (Narkowicz's fit): phones map scene light with an S-shaped curve."""
    return np.clip((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0, 1).astype(np.float32)


def camera_response(lin: np.ndarray, z: np.ndarray, focus_z: float, rng: np.random.Generator) -> np.ndarray:
    """Linear scene light (H, W, 3) and exact depth (m) to a phone camera's uint8 RGB (module doc)."""
    h, w = lin.shape[:2]
    near = z < np.percentile(z, 60)  # metering on the near part of the view (the subject)
    lum = lin.mean(-1)[near] if near.any() else lin.mean(-1)
    exposure = np.float32(0.18 / max(float(np.median(lum)), 1e-3) * rng.uniform(0.5, 1.5))
    temp = rng.uniform(-0.25, 0.25)  # colour temperature as a red / blue balance
    wb = np.array([np.exp(temp), 1.0, np.exp(-temp)], np.float32) * rng.uniform(0.95, 1.05, 3).astype(np.float32)
    x = lin * (exposure * wb)
    bright = np.maximum(x - 1.0, 0)
    if bright.any():  # glare: light scattered around over-exposed pixels
        x = x + cv2.GaussianBlur(bright, (0, 0), float(rng.uniform(4, 16)) * w / 1024) * np.float32(rng.uniform(0.2, 0.8))
    # depth of field: blur grows with |1/z - 1/z_focus|, three levels blended per pixel
    zz = np.where(z > 0, z, 10.0).astype(np.float32)
    k = rng.uniform(1.0, 4.0) * w / 1024
    sig = np.clip(k * np.abs(1 / zz - 1 / np.float32(focus_z)) * focus_z, 0, 6.0).astype(np.float32)
    levels = [0.0, 1.5, 4.0]
    out = x.copy()
    for lo, hi in zip(levels[:-1], levels[1:]):
        blurred = cv2.GaussianBlur(x, (0, 0), hi)
        a = cv2.GaussianBlur(np.clip((sig - lo) / (hi - lo), 0, 1), (0, 0), 2.0)[..., None]
        out = out * (1 - a) + blurred * a
    x = out
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / np.float32((w / 2) ** 2 + (h / 2) ** 2)
    x = x * (1 - np.float32(rng.uniform(0, 0.4)) * r2)[..., None]
    img = cv2.pow(_aces(x), 1 / 2.2)
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    hsv[..., 0] = (hsv[..., 0] + np.float32(rng.uniform(-6, 6))) % 360
    hsv[..., 1] = np.clip(hsv[..., 1] * np.float32(rng.uniform(0.9, 1.45)), 0, 1)
    img = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    amount = rng.uniform(0, 0.9)  # phones sharpen
    if amount > 0.1:
        img = np.clip(img + np.float32(amount) * (img - cv2.GaussianBlur(img, (0, 0), float(rng.uniform(1, 2.5)))), 0, 1)
    cv2.setRNGSeed(int(rng.integers(2**31)))
    grain = np.empty((h, w, 1), np.float32)
    cv2.randn(grain, 0.0, float(rng.uniform(0.5, 4.0)))
    chroma = np.empty((h // 4, w // 4, 3), np.float32)
    cv2.randn(chroma, 0.0, float(rng.uniform(0.0, 3.0)))
    img = img * np.float32(255) + grain + cv2.resize(chroma, (w, h), interpolation=cv2.INTER_LINEAR)
    rgb = np.clip(img, 0, 255).astype(np.uint8)
    q = int(rng.integers(*JPEG_QUALITY))
    ok, buf = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, q])
    return np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
