"""Point clouds of an image region: back-projection, open3d statistical outlier removal, PLY output."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..camera import CameraIntrinsics


def box_mask(bbox, shape: tuple[int, int]) -> np.ndarray:
    """Boolean (H, W) mask of a COCO xywh box on pixel edges (columns x .. x+w-1), clipped to the image."""
    x, y, w, h = (float(t) for t in bbox)
    if not all(np.isfinite([x, y, w, h])) or w <= 0 or h <= 0:
        return np.zeros(shape, bool)
    c0, r0 = max(0, int(np.ceil(x - 1e-9))), max(0, int(np.ceil(y - 1e-9)))
    c1, r1 = min(shape[1], int(np.ceil(x + w - 1e-9))), min(shape[0], int(np.ceil(y + h - 1e-9)))
    m = np.zeros(shape, bool)
    m[r0:r1, c0:c1] = True
    return m


def region_points(depth: np.ndarray, intrinsics: CameraIntrinsics, region: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) float64 of the pixels in ``region`` with a finite, positive depth."""
    d = np.asarray(depth, dtype=np.float64)
    sel = np.asarray(region, bool) & np.isfinite(d) & (d > 0)
    v, u = np.nonzero(sel)
    return intrinsics.backproject(np.stack([u, v], axis=-1), d[v, u]).reshape(-1, 3)


def to_o3d(points: np.ndarray) -> o3d.geometry.PointCloud:
    """An open3d point cloud of (N, 3) points."""
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64).reshape(-1, 3)))


def grid_knn(points: np.ndarray, pixels: np.ndarray, intrinsics: CameraIntrinsics, k: int,
             half: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Sorted distances (N, k) to each point's ``k`` nearest points (itself included) among the points of its
    (2 half + 1)^2 pixel window, and whether they are certainly its ``k`` nearest of the whole cloud.

    Certain when the k-th is nearer than any point outside the window can be: such a point lies beyond one
    of the four planes through the optical centre at pixel column u +- (half + 1) or row v +- (half + 1),
    which are ``z (half + 1) / f / sqrt(1 + a^2)`` away (a: the plane's slope). Distances are summed x, y, z
    and square-rooted as scipy's cKDTree does, so they are its numbers bit for bit. ``pixels``: (N, 2) integer
    (u, v), one point per pixel."""
    u, v = pixels[:, 0] - pixels[:, 0].min(), pixels[:, 1] - pixels[:, 1].min()
    h, w = int(v.max()) + 1, int(u.max()) + 1
    grid = np.full((3, h + 2 * half, w + 2 * half), 1e30)  # the empty pixels: 1e30 away
    grid[:, v + half, u + half] = points.T
    centre = grid[:, half:half + h, half:half + w]
    side = 2 * half + 1
    d2 = np.empty((side * side, h, w))
    for i in range(side * side):
        dv, du = divmod(i, side)
        e = grid[:, dv:dv + h, du:du + w] - centre
        e *= e
        np.add(e[0], e[1], out=d2[i])
        d2[i] += e[2]
    cand = d2.reshape(side * side, -1)[:, v * w + u].T
    near = np.sort(np.partition(cand, k - 1, axis=1)[:, :k], axis=1)
    z = points[:, 2]
    bound = np.full(len(z), np.inf)
    for px, c0, f in ((pixels[:, 0], intrinsics.cx, intrinsics.fx), (pixels[:, 1], intrinsics.cy, intrinsics.fy)):
        for s in (-1, 1):
            a = (px + s * (half + 1) - c0) / f
            bound = np.minimum(bound, z * (half + 1) / f / np.sqrt(1.0 + a * a))
    sure = near[:, -1] < (bound * bound) * (1.0 - 1e-9)
    return np.sqrt(near), sure


def knn_distances(points: np.ndarray, k: int, pixels: np.ndarray | None = None,
                  intrinsics: CameraIntrinsics | None = None) -> np.ndarray:
    """Sorted distances (N, k) of each point to its ``k`` nearest (itself included), as cKDTree gives them:
    from the image grid (:func:`grid_knn`) where ``pixels`` are given and one point per pixel, the tree for
    the points the grid cannot certify."""
    n = len(points)
    dist, sure = None, np.zeros(n, bool)
    if pixels is not None and intrinsics is not None and len(np.unique(pixels[:, 1] * (pixels[:, 0].max() + 1)
                                                                        + pixels[:, 0])) == n:
        dist, sure = grid_knn(points, np.asarray(pixels, np.int64), intrinsics, k)
    if sure.all():
        return dist
    rest = np.flatnonzero(~sure)
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)  # quicker to build, the same distances
    d_rest, _ = tree.query(points[rest], k=k)
    if dist is None:
        return d_rest
    dist[rest] = d_rest
    return dist


def remove_outliers(points: np.ndarray, nb_neighbors: int = 20, std_ratio: float = 2.0,
                    pixels: np.ndarray | None = None, intrinsics: CameraIntrinsics | None = None) -> np.ndarray:
    """Indices of the points kept by open3d's statistical outlier removal (all when too few to judge).

    open3d's ``remove_statistical_outlier`` computed with scipy's cKDTree: each point's mean distance to its
    ``nb_neighbors`` nearest points (itself included), kept when that mean is positive and below the cloud's
    mean + ``std_ratio`` x its SD (Bessel), the sums taken in open3d's order (sequential), so the same points
    come back bit for bit (``tests/estimators/test_position.py`` compares the two;
    :func:`remove_outliers_open3d` is the original call). With the points' ``pixels`` (N, 2) and
    ``intrinsics`` the neighbours come from the image grid (:func:`knn_distances`, 3-4x faster)."""
    n = len(points)
    if n <= nb_neighbors:
        return np.arange(n)
    p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    dist = knn_distances(p, nb_neighbors, pixels, intrinsics)
    avg = np.cumsum(dist, axis=1)[:, -1] / nb_neighbors  # std::accumulate: left to right
    pos = avg > 0  # open3d leaves a point whose neighbours all coincide with it out (and out of the mean)
    mean = np.cumsum(np.where(pos, avg, 0.0))[-1] / n
    sq = np.cumsum(np.where(pos, (avg - mean) * (avg - mean), 0.0))[-1]
    threshold = mean + std_ratio * math.sqrt(sq / (n - 1))
    return np.flatnonzero(pos & (avg < threshold))


def remove_outliers_open3d(points: np.ndarray, nb_neighbors: int = 20, std_ratio: float = 2.0) -> np.ndarray:
    """:func:`remove_outliers` by open3d itself (the reference the test compares with)."""
    n = len(points)
    if n <= nb_neighbors:
        return np.arange(n)
    _, idx = to_o3d(points).remove_statistical_outlier(nb_neighbors=nb_neighbors, std_ratio=std_ratio)
    return np.asarray(idx, dtype=np.int64)


def save_ply(points: np.ndarray, path: str | Path, colors: np.ndarray | None = None) -> Path:
    """Write points (N, 3) metres (optional colours (N, 3) in [0, 1] or uint8) to a PLY file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pc = to_o3d(points)
    if colors is not None:
        c = np.asarray(colors)
        c = c / 255.0 if c.dtype == np.uint8 else c
        pc.colors = o3d.utility.Vector3dVector(np.asarray(c, dtype=np.float64).reshape(-1, 3))
    if not o3d.io.write_point_cloud(str(path), pc):
        raise OSError(f"{path}: could not write the point cloud")
    return path
