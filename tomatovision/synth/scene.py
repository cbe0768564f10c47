"""A procedural greenhouse scene in the camera frame: a plant stem, trusses, fruits, peduncles, calyces, leaves.

Every part keeps its exact geometry, so labels are computed from the scene (synth/labels.py), never from an
estimator.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import meshes

FRUIT_TYPES = ("cherry", "round", "oblate")
STYLES = ("v1", "photo")  # v1: the benchmark's scenes (byte-stable); photo: synth/photo.py's sim-to-real scenes
RIPENESS_RGB = {"red": (0.72, 0.07, 0.04), "orange": (0.88, 0.42, 0.08), "green": (0.36, 0.56, 0.16)}


@dataclass
class Fruit:
    fruit_id: int
    center: np.ndarray
    rotation: np.ndarray  # columns: growth axis (calyx -> blossom), two transverse axes
    semi_axes: tuple[float, float, float]
    fruit_type: str
    ripeness: str
    albedo: np.ndarray
    peduncle_dir: np.ndarray  # unit direction of the peduncle where it leaves the fruit

    @property
    def axis(self) -> np.ndarray:
        return self.rotation[:, 0]

    @property
    def calyx_point(self) -> np.ndarray:
        return self.center - self.axis * self.semi_axes[0]

    def quadric(self) -> np.ndarray:
        """M with (p - c)^T M (p - c) = 1 on the surface."""
        d = np.diag([1 / self.semi_axes[0] ** 2, 1 / self.semi_axes[1] ** 2, 1 / self.semi_axes[2] ** 2])
        return self.rotation @ d @ self.rotation.T

    def support(self, direction: np.ndarray) -> float:
        """Half-extent of the fruit along a unit direction (support function)."""
        m_inv = self.rotation @ np.diag(np.square(self.semi_axes)) @ self.rotation.T
        return float(np.sqrt(direction @ m_inv @ direction))


@dataclass
class Tube:
    """A stem part: polyline centre line and radius; ``kind`` is peduncle or main_stem."""

    kind: str
    points: np.ndarray
    radius: float
    albedo: np.ndarray
    fruit_id: int | None = None


@dataclass
class Part:
    """Any other mesh: calyx or leaf."""

    kind: str
    verts: np.ndarray
    faces: np.ndarray
    albedo: np.ndarray
    fruit_id: int | None = None


@dataclass
class Scene:
    fruits: list[Fruit] = field(default_factory=list)
    tubes: list[Tube] = field(default_factory=list)
    parts: list[Part] = field(default_factory=list)
    background_z: float = 1.5
    light: dict = field(default_factory=dict)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _rotation_from_axis(axis: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    a = _unit(axis)
    r = _unit(np.cross(a, rng.normal(size=3)))
    return np.stack([a, r, np.cross(a, r)], -1)


def _jitter(rgb, rng, amount=0.08) -> np.ndarray:
    return np.clip(np.asarray(rgb) * (1 + rng.uniform(-amount, amount, 3)) + rng.uniform(-0.03, 0.03, 3), 0, 1)


def _sample_fruit_shape(rng) -> tuple[str, tuple[float, float, float]]:
    kind = FRUIT_TYPES[rng.choice(3, p=[0.35, 0.4, 0.25])]
    if kind == "cherry":
        b = rng.uniform(0.010, 0.016)
        a = b * rng.uniform(1.15, 1.45)
    elif kind == "round":
        b = rng.uniform(0.018, 0.038)
        a = b * rng.uniform(0.92, 1.08)
    else:
        b = rng.uniform(0.026, 0.045)
        a = b * rng.uniform(0.68, 0.85)
    b2 = b * rng.uniform(0.94, 1.06)
    return kind, (float(min(a, 0.045)), float(b), float(min(b2, 0.045)))


def _peduncle_direction(category: str, to_cam: np.ndarray, rng) -> np.ndarray:
    """A peduncle direction at the fruit whose angle to the camera direction falls in the category's range."""
    lo, hi = {"I": (12, 52), "II": (68, 112), "III": (128, 168)}[category]
    alpha = np.radians(rng.uniform(lo, hi))
    up = np.array([0.0, -1.0, 0.0])
    up_perp = _unit(up - np.dot(up, to_cam) * to_cam)
    side = _unit(np.cross(to_cam, up_perp))
    psi = np.radians(rng.uniform(-75, 75) if category == "II" else rng.uniform(-40, 40))
    w = np.cos(psi) * up_perp + np.sin(psi) * side
    return _unit(np.cos(alpha) * to_cam + np.sin(alpha) * w)


def _truss(sc: Scene, rng, focus: np.ndarray, z_min: float, z_max: float, stem_x: float, stem_z: float,
           n: int, ped_albedo, stem_albedo, tries: int = 3, spread: float = 0.006) -> None:
    """One truss: a rachis from the main stem toward ``focus`` and fruits hanging from it on peduncles.

    Fruit centres are kept between ``z_min`` and ``z_max`` metres from the camera; ``tries`` attachment points
    are drawn per fruit, ``spread`` (m) scatters them sideways around the rachis.
    """
    up = np.array([0.0, -1.0, 0.0])
    start = np.array([stem_x, focus[1] - rng.uniform(0.06, 0.12), stem_z])
    end = focus + np.array([rng.normal() * 0.03, -rng.uniform(0.03, 0.07), rng.normal() * 0.02])
    mid = 0.5 * (start + end) + np.array([0.0, -rng.uniform(0.01, 0.05), rng.normal() * 0.02])
    rachis = meshes.bezier(start, mid, end, 40)
    ts = np.sort(rng.uniform(0.35, 1.0, n * tries))
    placed = 0
    for tt in ts:
        if placed == n:
            break
        attach = rachis[min(int(tt * 39), 39)]
        kind, axes = _sample_fruit_shape(rng)
        cat = ("I", "II", "III")[rng.choice(3, p=[0.5, 0.27, 0.23])]
        guess = attach + np.array([0.0, 0.05, 0.0])
        ped_dir = _peduncle_direction(cat, _unit(-guess), rng)
        p1 = attach - up * rng.uniform(0.012, 0.035) + rng.normal(size=3) * [spread, 0.002, spread]
        calyx = p1 - ped_dir * rng.uniform(0.012, 0.03)
        calyx_dir = _unit(ped_dir + rng.uniform(0.2, 1.2) * up)  # the fruit hangs from its peduncle
        c = calyx - calyx_dir * axes[0]
        if not z_min <= np.linalg.norm(c) <= z_max or any(
                np.linalg.norm(c - f.center) < max(axes) + max(f.semi_axes) + 0.002 for f in sc.fruits):
            continue
        rot = _rotation_from_axis(-calyx_dir, rng)
        ripe = ("red", "orange", "green")[rng.choice(3, p=sc.light["ripeness_p"])]
        f = Fruit(len(sc.fruits), c, rot, axes, kind, ripe, _jitter(RIPENESS_RGB[ripe], rng), ped_dir)
        sc.fruits.append(f)
        pts = meshes.bezier(f.calyx_point, p1, attach, 20)
        sc.tubes.append(Tube("peduncle", pts, float(rng.uniform(0.002, 0.004)), _jitter(ped_albedo, rng, 0.05),
                             f.fruit_id))
        placed += 1
    sc.tubes.append(Tube("main_stem", rachis, float(rng.uniform(0.003, 0.0045)), stem_albedo))


@dataclass(frozen=True)
class LeafRecipe:
    """How compound leaves are drawn (:func:`leaves`): counts, depths, spread, colour and leaflet sizes."""

    count: tuple[int, int]  # leaves (numpy bounds, upper exclusive)
    front_p: float  # share in front of the trusses (occluders)
    front_z: tuple[float, float]  # their depth, as fractions of the view's depth
    back_z: float  # the others lie up to this far behind it (m)
    spread: float  # leaf bases scatter this many view half-widths around the focus
    albedo: tuple[float, float, float]
    albedo_jitter: float
    leaflets: tuple[int, int]
    step: float  # leaflet spacing along the leaf (m)
    normal_xy: float  # how far leaflets tilt from facing the camera
    length: tuple[float, float]  # leaflet length (m)
    width: tuple[float, float]  # as a fraction of the length
    curl: float
    make: object = None  # (rng, origin, direction, normal, length, width, curl) -> mesh; None: meshes.leaflet


LEAVES_V1 = LeafRecipe((3, 10), 0.35, (0.55, 0.95), 0.3, 0.5, (0.20, 0.42, 0.11), 0.3, (2, 6), 0.04, 0.5,
                       (0.04, 0.11), (0.22, 0.38), 0.5)


def leaves(sc: Scene, rng, focus, half_w: float, zc: float, r: LeafRecipe) -> None:
    """Compound leaves (``r``): some occluding in front of the trusses, most behind."""
    for _ in range(int(rng.integers(*r.count))):
        front = rng.random() < r.front_p
        z = rng.uniform(*r.front_z) * zc if front else zc + rng.uniform(0.0, r.back_z)
        base = np.array([focus[0] + rng.normal() * r.spread * half_w, focus[1] + rng.normal() * r.spread * half_w, z])
        d = _unit([rng.normal(), rng.normal(), rng.normal() * 0.3])
        alb = _jitter(r.albedo, rng, r.albedo_jitter)
        for j in range(int(rng.integers(*r.leaflets))):
            o = base + d * j * r.step + rng.normal(size=3) * [r.step / 4, r.step / 4, r.step / 8]
            dd = _unit(d + np.cross(d, [0, 0, 1]) * rng.choice([-1, 1]) * rng.uniform(0.5, 1.5))
            normal = _unit([rng.normal() * r.normal_xy, rng.normal() * r.normal_xy, -1.0])
            L = rng.uniform(*r.length)
            width, curl = L * rng.uniform(*r.width), rng.uniform(-r.curl, r.curl)
            v, fc = (r.make(rng, o, dd, normal, L, width, curl) if r.make else
                     meshes.leaflet(o, dd, normal, L, width, curl))
            sc.parts.append(Part("leaf", v, fc, _jitter(alb, rng, 0.08)))


def sample_v1_scene(rng: np.random.Generator, z_range=(0.15, 0.8), n_fruit=(3, 7)) -> Scene:
    """Sample a greenhouse view in the camera frame: 1-2 trusses on a main stem, leaves, background (the
    benchmark's "v1" style; every style: :func:`tomatovision.synth.styles.sample_scene`)."""
    sc = Scene()
    sc.light["ripeness_p"] = rng.dirichlet([2, 1, 1.5])
    zc = rng.uniform(z_range[0] + 0.04, z_range[1] - 0.06)
    half_w = 0.7 * zc  # half width of the view at that depth (D405 ~ 73 deg HFOV)
    focus = np.array([rng.uniform(-0.35, 0.35) * half_w, rng.uniform(-0.1, 0.45) * half_w, zc])
    stem_albedo = _jitter((0.28, 0.42, 0.16), rng, 0.15)
    ped_albedo = _jitter((0.33, 0.50, 0.18), rng, 0.15)
    stem_z = zc + rng.uniform(0.07, 0.14)
    stem_x = focus[0] + rng.choice([-1, 1]) * rng.uniform(0.06, 0.2)
    _truss(sc, rng, focus, *z_range, stem_x, stem_z, int(rng.integers(*n_fruit)), ped_albedo, stem_albedo)
    if rng.random() < 0.5:  # a second truss, higher or lower on the same stem
        f2 = focus + np.array([rng.normal() * 0.08, rng.choice([-1, 1]) * rng.uniform(0.12, 0.25), rng.normal() * 0.03])
        _truss(sc, rng, f2, *z_range, stem_x, stem_z, int(rng.integers(*n_fruit)), ped_albedo, stem_albedo)

    ys = np.linspace(-1.5 * zc - 0.3, 1.5 * zc + 0.3, 40)
    wob = rng.uniform(0.005, 0.03)
    stem_pts = np.stack([stem_x + wob * np.sin(ys * rng.uniform(3, 8) + rng.uniform(0, 6)), ys,
                         stem_z + 0.3 * wob * np.cos(ys * 5)], -1)
    sc.tubes.append(Tube("main_stem", stem_pts, float(rng.uniform(0.005, 0.009)), stem_albedo))

    for f in sc.fruits:  # calyces
        r = f.semi_axes[1] * rng.uniform(0.45, 0.7)
        v, fc = meshes.ellipsoid(f.calyx_point - f.axis * 0.001, f.rotation, (0.0022, r, r), 10)
        sc.parts.append(Part("calyx", v, fc, _jitter((0.20, 0.38, 0.10), rng, 0.2), f.fruit_id))

    leaves(sc, rng, focus, half_w, zc, LEAVES_V1)
    sc.background_z = float(stem_z + rng.uniform(0.2, 1.5))
    sc.light.update(direction=_unit([rng.uniform(-1, 1), rng.uniform(-1.2, 0.3), rng.uniform(-1, -0.2)]),
                    ambient=float(rng.uniform(0.15, 0.4)), diffuse=float(rng.uniform(0.5, 1.0)),
                    specular=float(rng.uniform(0.15, 0.6)), shininess=float(rng.uniform(15, 70)),
                    camera_light=float(rng.uniform(0.0, 0.35)))
    return sc
