"""Triangle meshes of the scene's parts (numpy vertices/faces, added to open3d's RaycastingScene)."""
from __future__ import annotations

import numpy as np

_SPHERE_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def unit_sphere(resolution: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """UV sphere of radius 1: (V, 3) float32 vertices and (F, 3) int32 faces."""
    if resolution not in _SPHERE_CACHE:
        n_lat, n_lon = resolution, 2 * resolution
        lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
        lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
        la, lo = np.meshgrid(lat, lon, indexing="ij")
        ring = np.stack([np.sin(la) * np.cos(lo), np.cos(la), np.sin(la) * np.sin(lo)], -1).reshape(-1, 3)
        verts = np.vstack([[0, 1, 0], ring, [0, -1, 0]])
        faces = []
        idx = lambda i, j: 1 + i * n_lon + (j % n_lon)  # noqa: E731
        for j in range(n_lon):
            faces.append([0, idx(0, j + 1), idx(0, j)])
            faces.append([len(verts) - 1, idx(n_lat - 2, j), idx(n_lat - 2, j + 1)])
        for i in range(n_lat - 2):
            for j in range(n_lon):
                a, b, c, d = idx(i, j), idx(i, j + 1), idx(i + 1, j), idx(i + 1, j + 1)
                faces += [[a, b, d], [a, d, c]]
        _SPHERE_CACHE[resolution] = (verts.astype(np.float32), np.asarray(faces, np.int32))
    return _SPHERE_CACHE[resolution]


def ellipsoid(center, rotation: np.ndarray, semi_axes, resolution: int = 24):
    """Ellipsoid mesh; ``rotation`` columns are the body axes (first = growth axis, length semi_axes[0]).

    The unit sphere's y axis maps to the growth axis.
    """
    v, f = unit_sphere(resolution)
    a, b, c = semi_axes
    local = np.stack([v[:, 0] * b, v[:, 1] * a, v[:, 2] * c], -1)
    basis = np.stack([rotation[:, 1], rotation[:, 0], rotation[:, 2]], -1)  # local x,y,z -> body b, axis, c
    return (local @ basis.T + np.asarray(center)).astype(np.float32), f


def frames_along(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tangents and parallel-transported normals/binormals along a polyline (N, 3)."""
    t = np.gradient(points, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True) + 1e-12
    ref = np.array([1.0, 0, 0]) if abs(t[0, 0]) < 0.9 else np.array([0, 0, 1.0])
    n = np.empty_like(points)
    n[0] = np.cross(t[0], ref)
    n[0] /= np.linalg.norm(n[0])
    for i in range(1, len(points)):
        v = n[i - 1] - np.dot(n[i - 1], t[i]) * t[i]
        nv = np.linalg.norm(v)
        n[i] = v / nv if nv > 1e-9 else n[i - 1]
    return t, n, np.cross(t, n)


def tube(points: np.ndarray, radius, sides: int = 10):
    """Closed tube mesh along a polyline with per-point or scalar radius (capped ends)."""
    points = np.asarray(points, float)
    r = np.broadcast_to(np.asarray(radius, float), (len(points),))
    _, n, b = frames_along(points)
    ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.cos(ang)[None, :, None] * n[:, None, :] + np.sin(ang)[None, :, None] * b[:, None, :]
    verts = (points[:, None, :] + r[:, None, None] * ring).reshape(-1, 3)
    m = len(points)
    i = np.arange(m - 1)[:, None]
    j = np.arange(sides)[None, :]
    a, bb = i * sides + j, i * sides + (j + 1) % sides
    c, d = a + sides, bb + sides
    faces = np.concatenate([np.stack([a, c, bb], -1).reshape(-1, 3), np.stack([bb, c, d], -1).reshape(-1, 3)])
    start, end = len(verts), len(verts) + 1
    verts = np.vstack([verts, points[0], points[-1]])
    cap0 = np.stack([np.full(sides, start), (np.arange(sides) + 1) % sides, np.arange(sides)], -1)
    last = (m - 1) * sides
    cap1 = np.stack([np.full(sides, end), last + np.arange(sides), last + (np.arange(sides) + 1) % sides], -1)
    return verts.astype(np.float32), np.concatenate([faces, cap0, cap1]).astype(np.int32)


def leaflet(origin, direction, normal, length: float, width: float, curl: float, n: int = 8):
    """A leaflet: a lens-shaped strip of ``length`` along ``direction``, bending by ``curl`` along ``normal``."""
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    nn = np.asarray(normal, float)
    nn = nn - np.dot(nn, d) * d
    nn /= np.linalg.norm(nn)
    side = np.cross(d, nn)
    s = np.linspace(0, 1, n)
    w = width * np.sin(np.pi * np.clip(s, 0, 1)) ** 0.8 + 1e-4
    rows = []
    for k, off in enumerate((-1.0, 0.0, 1.0)):
        bend = curl * s**2 * length + (0.15 * width * (1 - off * off))
        rows.append(origin + np.outer(s * length, d) + np.outer(off * w, side) + np.outer(bend, nn))
    verts = np.concatenate(rows)
    faces = []
    for r in range(2):
        for i in range(n - 1):
            a, b, c, e = r * n + i, r * n + i + 1, (r + 1) * n + i, (r + 1) * n + i + 1
            faces += [[a, c, b], [b, c, e]]
    return verts.astype(np.float32), np.asarray(faces, np.int32)


def bezier(p0, p1, p2, n: int) -> np.ndarray:
    """Quadratic Bezier curve sampled at n points."""
    t = np.linspace(0, 1, n)[:, None]
    return (1 - t) ** 2 * np.asarray(p0) + 2 * (1 - t) * t * np.asarray(p1) + t**2 * np.asarray(p2)


def catmull_rom(points: np.ndarray, per_segment: int = 12) -> np.ndarray:
    """Smooth curve through control points (N >= 2)."""
    p = np.asarray(points, float)
    if len(p) == 2:
        return np.linspace(p[0], p[1], per_segment + 1)
    p = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    out = []
    t = np.linspace(0, 1, per_segment, endpoint=False)[:, None]
    for i in range(1, len(p) - 2):
        p0, p1, p2, p3 = p[i - 1], p[i], p[i + 1], p[i + 2]
        out.append(0.5 * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
                          + (-p0 + 3 * p1 - 3 * p2 + p3) * t**3))
    out.append(p[-2][None])
    return np.concatenate(out)
