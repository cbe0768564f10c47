"""The position estimators' fast paths (issue 24): the frame's sphere refinements solved as one batch, the
outlier removal's neighbours from the image grid, each checked against the computation it replaces (the same
numbers, bit for bit)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tomatovision.estimators.pointcloud import box_mask, grid_knn, knn_distances, remove_outliers, \
    remove_outliers_open3d
from tomatovision.estimators.position import (_lm_rays, _RayBatch, estimate_position, estimate_positions,
                                              refine_spheres_ray, robust_lm, sphere_jacobian, sphere_residuals,
                                              unit_z_rays)
from tomatovision.instances import mask_bbox

from .test_position import INTR, NOISE, scene

STARTS = [((0.004, -0.003, 0.37, 0.024), 0.002), ((0.0, 0.0, 0.36, 0.02), 0.01), ((0.01, 0.01, 0.4, 0.035), 0.001)]


def _points(seed, stride=5):
    frame, mask = scene((0.0, 0.0, 0.35), noise=NOISE, seed=seed)
    v, u = np.nonzero(mask & (frame.depth > 0))
    return INTR.backproject(np.stack([u, v], -1), frame.depth[v, u].astype(float))[::stride]


def _previous_refinement(p, x0, loss):
    """The refinement before batching (robust_lm on sphere_residuals / sphere_jacobian, two passes)."""
    rays = unit_z_rays(p)
    fun = lambda x: sphere_residuals(p, x[:3], x[3], "ray", rays)  # noqa: E731
    jac = lambda x: sphere_jacobian(p, x[:3], x[3], "ray", rays)  # noqa: E731
    x, sig = np.asarray(x0, float), max(1.4826 * float(np.median(np.abs(fun(np.asarray(x0))))), 2e-4)
    for _ in range(2):
        x = robust_lm(fun, jac, x, loss, 3.0 * sig)
        sig = max(1.4826 * float(np.median(np.abs(fun(x)))), 1e-5)
    return x, sig


@pytest.mark.parametrize("loss", ["soft_l1", "linear"])
def test_batched_lm_takes_robust_lm_s_steps(loss):
    """Each fit of a batch takes robust_lm's steps with the same numbers, bit for bit (also where rays miss the
    sphere during the iterations), alone or with others."""
    sets = [_points(seed) for seed in range(3)]
    x0 = np.array([s for s, _ in STARTS])
    scales = np.array([f for _, f in STARTS])
    both = _lm_rays(_RayBatch(sets), x0, loss, scales, np.full(3, np.inf))
    for k, p in enumerate(sets):
        rays = unit_z_rays(p)
        ref = robust_lm(lambda x: sphere_residuals(p, x[:3], x[3], "ray", rays),
                        lambda x: sphere_jacobian(p, x[:3], x[3], "ray", rays), x0[k], loss, scales[k])
        alone = _lm_rays(_RayBatch([p]), x0[k:k + 1], loss, scales[k:k + 1], np.array([np.inf]))[0]
        assert np.array_equal(alone, ref) and np.array_equal(both[k], ref)


def test_batched_refinement_is_the_previous_one():
    """refine_spheres_ray (both passes, residual scales) gives the per-fit refinement's numbers, bit for bit."""
    sets = [_points(seed, stride=3) for seed in range(3)]
    x0 = np.array([s for s, _ in STARTS])
    x, sd = refine_spheres_ray(sets, x0)
    for k, p in enumerate(sets):
        ref, sig = _previous_refinement(p, x0[k], "soft_l1")
        assert np.array_equal(x[k], ref) and sd[k] == sig


def test_a_fit_running_off_to_a_plane_stops_and_is_refused():
    """A flat patch: the sphere grows toward a plane; the refinement stops once the radius passes r_max and the
    estimate is refused for its radius."""
    v, u = np.mgrid[200:240, 300:340]
    p = INTR.backproject(np.stack([u.ravel(), v.ravel()], -1), np.full(u.size, 0.4))
    p[:, 2] += np.random.default_rng(0).normal(0, 2e-4, len(p))
    x, _ = refine_spheres_ray([p], np.array([[0.0, 0.0, 0.43, 0.03]]), r_max=1.0)
    assert 1.0 < x[0, 3] < 3.0
    depth = np.zeros((INTR.height, INTR.width), np.float32)
    depth[200:240, 300:340] = 0.4 + np.random.default_rng(1).normal(0, 2e-4, (40, 40))
    from tomatovision.frame import RGBDFrame

    frame = RGBDFrame(np.zeros((INTR.height, INTR.width, 3), np.uint8), depth, INTR)
    r = estimate_position(frame, bbox=(300, 200, 40, 40), region="box", method="sphere-lsq")
    assert not r.ok and "fitted radius" in r.reason


def test_estimate_positions_is_estimate_position_one_by_one():
    """The frame's estimates in one call (refinements batched) equal each estimate alone, bit for bit."""
    requests = []
    for seed, centre in enumerate([(0.0, 0.0, 0.35), (0.06, -0.03, 0.42), (-0.05, 0.04, 0.3)]):
        frame, mask = scene(centre, noise=NOISE, seed=seed)
        for method in ("cap-mean", "sphere-lsq", "sphere-ransac"):
            for region in ("mask", "box"):
                requests.append(dict(frame=frame, mask=mask, method=method, region=region, seed=seed))
    together = estimate_positions(requests)
    for req, est in zip(requests, together):
        alone = estimate_position(**req)
        assert est.ok and alone.ok and est.center == alone.center and est.radius_m == alone.radius_m
        assert est.n_inliers == alone.n_inliers


def test_grid_neighbours_are_ckdtree_s_bit_for_bit():
    """The k nearest from the image grid: cKDTree's distances exactly, where certified (most points of a noisy
    cap) and after the tree's fallback; the outlier removal keeps open3d's points, flying pixels included."""
    rng = np.random.default_rng(5)
    for seed in range(4):
        frame, mask = scene((0.03 * seed - 0.04, 0.01, 0.3 + 0.06 * seed), noise=NOISE, seed=seed)
        depth = frame.depth.astype(float)
        fly = rng.random(depth.shape) < 0.01  # flying pixels: their depth off by up to 20 %
        depth[fly] *= rng.uniform(0.8, 1.2, int(fly.sum()))
        for region in (mask, box_mask(mask_bbox(mask), mask.shape)):
            v, u = np.nonzero(region & (depth > 0))
            pix = np.stack([u, v], -1)
            pts = INTR.backproject(pix, depth[v, u])
            ref, _ = cKDTree(pts).query(pts, k=20)
            near, sure = grid_knn(pts, pix, INTR, 20)
            assert sure.mean() > 0.5 and np.array_equal(near[sure], ref[sure])
            assert np.array_equal(knn_distances(pts, 20, pix, INTR), ref)
            assert np.array_equal(remove_outliers(pts, pixels=pix, intrinsics=INTR), remove_outliers_open3d(pts))
    dup = np.zeros((30, 2), np.int64)  # one pixel twice: the tree alone
    pts = rng.normal(size=(30, 3))
    assert np.array_equal(knn_distances(pts, 20, dup, INTR), cKDTree(pts).query(pts, k=20)[0])


def test_noise_floor_basis_is_np_cross_s():
    """The noise floor's transverse basis: the hand-written cross product is np.cross's, bit for bit."""
    from tomatovision.estimators.noise_floor import _cross

    rng = np.random.default_rng(2)
    for a, b in rng.normal(size=(200, 2, 3)):
        assert np.array_equal(_cross(a, b), np.cross(a, b))


def test_a_misspelt_argument_is_an_error():
    """estimate_positions takes estimate_position's arguments: an unknown one raises, naming it."""
    from tomatovision.estimators.position import estimate_positions

    with pytest.raises(TypeError, match="methd"):
        estimate_positions([{"frame": None, "mask": None, "methd": "sphere-lsq"}])
