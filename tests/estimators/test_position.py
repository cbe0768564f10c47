"""Fruit-centre position (soft-gripper-faster-rcnn-sphere-fit.txt sec. III.B and sphere fits) on rendered spheres."""
from __future__ import annotations

import math

import numpy as np
import open3d as o3d
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.estimators import estimate_position
from tomatovision.estimators.noise_floor import ray_ellipsoid
from tomatovision.estimators.pointcloud import box_mask, region_points, remove_outliers, save_ply
from tomatovision.estimators.position import box_radius, depth_noise_sigma
from tomatovision.frame import RGBDFrame
from tomatovision.instances import mask_bbox
from tomatovision.depth_noise import DepthNoiseModel

INTR = CameraIntrinsics.from_model("d405")
NOISE = DepthNoiseModel.for_camera("d405")
R = 0.03
SPHERE_METHODS = ("sphere-lsq", "sphere-ransac")


def scene(center=(0.0, 0.0, 0.35), r=R, noise=None, seed=0, background=0.9):
    """Sphere in front of a flat background, no depth at grazing pixels; returns (frame, silhouette mask)."""
    hits = ray_ellipsoid(center, (r, r, r), (0, 1, 0), INTR)
    z = hits.depth.copy()
    if noise is not None:
        z[hits.mask] += np.random.default_rng(seed).normal(0, noise.sigma_z(z[hits.mask]))
    mask = hits.mask
    z[mask & (hits.cos_incidence < NOISE.grazing_cos)] = 0.0
    z = np.where(mask, z, background)
    return RGBDFrame(np.zeros((INTR.height, INTR.width, 3), np.uint8), z.astype(np.float32), INTR), mask


def err_mm(res, center):
    assert res.ok, res.reason
    return 1000.0 * (np.asarray(res.center) - np.asarray(center))


@pytest.mark.parametrize("center", [(0.0, 0.0, 0.35), (0.08, -0.04, 0.35)])
@pytest.mark.parametrize("method", SPHERE_METHODS)
@pytest.mark.parametrize("region", ["mask", "box"])
def test_sphere_fits_noise_free_exact(center, method, region):
    frame, mask = scene(center)
    res = estimate_position(frame, mask=mask, method=method, region=region)
    assert np.linalg.norm(err_mm(res, center)) < 0.05 and res.radius_m == pytest.approx(R, abs=5e-5)
    assert res.method == method and res.region == region and res.n_inliers > 0.85 * mask.sum()


def test_bbox_mean_bias_noise_free():
    """Paper's mean + radius overshoots by ~ r/3 minus the dropped rim; the 2r/3 shift (cap-mean) is closer."""
    center = (0.0, 0.0, 0.35)
    frame, mask = scene(center)
    paper = err_mm(estimate_position(frame, mask=mask, method="bbox-mean"), center)
    cap = err_mm(estimate_position(frame, mask=mask, method="cap-mean"), center)
    assert np.abs(paper[:2]).max() < 0.05 and 6.5 < paper[2] < 9.5  # measured +7.9 mm
    assert abs(cap[2]) < 3.0 and abs(cap[2]) < abs(paper[2]) / 3  # measured -2.2 mm
    box = err_mm(estimate_position(frame, mask=mask, method="bbox-mean", region="box"), center)
    assert abs(box[2] - paper[2]) < 1.5  # the consensus filter drops the background wall in the box


def test_bbox_radius_from_box():
    frame, mask = scene()
    res = estimate_position(frame, mask=mask, method="bbox-mean")
    assert res.radius_m == pytest.approx(R, rel=0.02) and res.extra["radius_box_m"] == res.radius_m
    assert estimate_position(frame, mask=mask, method="bbox-mean", radius_prior=0.025).radius_m == 0.025
    r, cut = box_radius((0, 100, 20, 52), 0.35, INTR, (480, 640))  # cut at the left edge: use the height
    assert cut and r == pytest.approx(0.5 * 52 / 433 * 0.35 / (1 - math.sqrt(0.5) * 0.5 * 52 / 433))


@pytest.mark.parametrize("method,tol", [("sphere-lsq", 0.5), ("sphere-ransac", 1.0)])
def test_sphere_fits_with_d405_noise(method, tol):
    center = (0.03, 0.02, 0.35)
    frame, mask = scene(center, noise=NOISE, seed=1)
    res = estimate_position(frame, mask=mask, method=method)
    assert np.linalg.norm(err_mm(res, center)) < tol and abs(res.radius_m - R) < 1e-3
    assert res.extra["noise_sigma_m"] == pytest.approx(float(NOISE.sigma_z(0.33)), rel=0.25)


def test_consensus_and_ransac_reject_a_leaf_and_flying_pixels():
    center = (0.0, 0.0, 0.35)
    frame, mask = scene(center, noise=NOISE, seed=2)
    d = frame.depth.copy()
    x, y, w, h = mask_bbox(mask)
    leaf = np.zeros(d.shape, bool)
    leaf[int(y):int(y + h * 0.25), int(x):int(x + w)] = True  # a leaf 4 cm in front over the top quarter
    d[leaf] = 0.29
    rng = np.random.default_rng(5)
    fly = mask & ~leaf & (rng.random(d.shape) < 0.04)  # 4 % flying pixels toward the background
    d[fly] = rng.uniform(0.36, 0.9, fly.sum())
    frame = RGBDFrame(frame.rgb, d, INTR)
    for method, tol in (("sphere-ransac", 1.0), ("sphere-lsq", 1.0)):
        res = estimate_position(frame, mask=mask, method=method, region="box")
        assert np.linalg.norm(err_mm(res, center)) < tol, method


def test_radius_prior_helps_on_a_small_cap():
    center = (0.0, 0.0, 0.5)
    v, u = np.mgrid[: INTR.height, : INTR.width]
    errs = {"free": [], "fixed": []}
    for seed in range(6):
        frame, mask = scene(center, noise=NOISE, seed=seed)
        cap = mask & (np.hypot(u - INTR.cx, v - INTR.cy) < 0.4 * R * INTR.fx / 0.5)  # central 40 % of the disk
        box = mask_bbox(mask)  # the fruit's box; only its central cap has depth
        errs["free"].append(np.linalg.norm(err_mm(estimate_position(frame, mask=cap, bbox=box, method="sphere-lsq"),
                                                  center)))
        fixed = estimate_position(frame, mask=cap, method="sphere-lsq", radius_prior=R, prior_sigma_m=0.0)
        assert fixed.radius_m == R
        errs["fixed"].append(np.linalg.norm(err_mm(fixed, center)))
    rms = {k: math.sqrt(np.mean(np.square(e))) for k, e in errs.items()}
    assert rms["fixed"] < 1.5 and rms["free"] > 2 * rms["fixed"]  # measured ~1.0 vs ~6 mm


def test_ransac_is_deterministic_per_seed():
    frame, mask = scene((0.01, 0.0, 0.4), noise=NOISE, seed=4)
    a = estimate_position(frame, mask=mask, method="sphere-ransac", seed=7)
    b = estimate_position(frame, mask=mask, method="sphere-ransac", seed=7)
    assert a.center == b.center and a.n_inliers == b.n_inliers


def test_fruit_cut_by_border():
    center = ((10 - INTR.cx) * 0.35 / INTR.fx, 0.0, 0.35)  # centre 10 px from the left edge
    frame, mask = scene(center)
    assert mask[:, 0].any()
    res = estimate_position(frame, mask=mask, method="sphere-lsq")
    assert res.truncated and np.linalg.norm(err_mm(res, center)) < 0.1
    mean = estimate_position(frame, mask=mask, method="bbox-mean")
    assert mean.ok and mean.truncated and mean.radius_m == pytest.approx(R, rel=0.05)


def test_degenerate_inputs_are_not_ok():
    frame, mask = scene()
    empty = np.zeros_like(mask)
    for method in ("bbox-mean", "cap-mean", "sphere-lsq", "sphere-ransac"):
        r = estimate_position(frame, mask=empty, method=method)
        assert not r.ok and r.center is None and "empty" in r.reason
        nodepth = RGBDFrame(frame.rgb, np.zeros_like(frame.depth), INTR)
        r = estimate_position(nodepth, mask=mask, method=method)
        assert not r.ok and r.center is None and r.n_points == 0
        few = empty.copy()
        few[240, 318:323] = True  # 5 pixels
        r = estimate_position(frame, mask=few, method=method)
        assert not r.ok and "< 10" in r.reason
    assert not estimate_position(frame, method="sphere-lsq").ok  # region "mask" without a mask
    assert not estimate_position(frame, region="box").ok  # neither box nor mask
    assert not estimate_position(frame, mask=mask[:10]).ok
    plane = RGBDFrame(frame.rgb, np.full_like(frame.depth, 0.4), INTR)  # a wall: no plausible sphere
    r = estimate_position(plane, bbox=(200, 150, 80, 80), region="box", method="sphere-lsq")
    assert not r.ok and r.center is None and r.reason


def test_pointcloud_helpers(tmp_path):
    m = box_mask((10, 20, 5, 3), (40, 40))
    assert m.sum() == 15 and m[20:23, 10:15].all()
    assert box_mask((-3, -3, 5, 5), (40, 40)).sum() == 4 and box_mask((0, 0, 0, 5), (40, 40)).sum() == 0
    frame, mask = scene()
    pts = region_points(frame.depth, INTR, mask)
    valid = mask & (frame.depth > 0)  # grazing pixels have no depth
    assert pts.shape == (int(valid.sum()), 3) == (4281, 3) and np.allclose(pts[:, 2], frame.depth[valid])
    assert np.allclose(INTR.project(pts), np.stack(np.nonzero(valid)[::-1], -1))
    noisy = np.vstack([pts, [[0.5, 0.5, 2.0]]])
    keep = remove_outliers(noisy)
    assert len(noisy) - 1 not in keep and len(keep) > 0.95 * len(pts)
    path = save_ply(pts, tmp_path / "sub" / "fruit.ply")
    back = np.asarray(o3d.io.read_point_cloud(str(path)).points)
    assert back.shape == pts.shape and np.allclose(back, pts, atol=1e-6)


def test_depth_noise_sigma_estimate():
    frame, mask = scene((0.0, 0.0, 0.5), noise=NOISE, seed=9)
    assert depth_noise_sigma(frame.depth, mask) == pytest.approx(float(NOISE.sigma_z(0.48)), rel=0.15)
    clean, mask = scene((0.0, 0.0, 0.5))
    assert depth_noise_sigma(clean.depth, mask) < 1e-4


def test_ransac_with_a_single_inlier_among_many_points_does_not_crash():
    """The adaptive iteration count must survive an inlier ratio so small that 1 - w**4 rounds to 1."""
    from tomatovision.estimators.position import ransac_sphere

    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.05, 0.05, (200000, 3)) + [0, 0, 0.4]  # spheres through 4 of them fit the radius range
    res = ransac_sphere(pts, rng, 1e-12, 60, (0.004, 0.12), "normal")
    assert res is None or len(res) == 3


@pytest.mark.parametrize("kind", ["ray", "normal"])
def test_sphere_jacobian_matches_finite_differences(kind):
    from scipy.optimize._numdiff import approx_derivative

    from tomatovision.estimators.position import sphere_jacobian, sphere_residuals

    frame, mask = scene((0.01, -0.005, 0.4), noise=NOISE, seed=2)
    p = region_points(frame.depth, INTR, mask)
    p = np.r_[p, [[0.08, 0.0, 0.41], [0.0, 0.09, 0.40]]]  # two rays that miss the sphere: the other branch
    for x in (np.array([0.011, -0.004, 0.428, 0.029]), np.array([0.0, 0.0, 0.43, 0.025])):
        num = approx_derivative(lambda y: sphere_residuals(p, y[:3], y[3], kind), x, method="3-point")
        ana = sphere_jacobian(p, x[:3], x[3], kind)
        d = p / p[:, 2:]
        qa, qb = (d * d).sum(1), d @ x[:3]
        smooth = np.abs(qb * qb - qa * (x[:3] @ x[:3] - x[3] ** 2)) > 1e-5  # off the tangent rays' kink
        assert smooth.sum() > 0.95 * len(p) and (~smooth[-2:]).sum() == 0
        assert np.allclose(ana[smooth], num[smooth], rtol=1e-3, atol=1e-4), np.abs(ana - num)[smooth].max()


def test_outlier_removal_returns_open3d_s_points():
    """The cKDTree computation keeps exactly the points open3d's remove_statistical_outlier keeps: noisy caps,
    flying pixels, a box's background and a cluster of coincident points (mean distance 0: open3d drops it)."""
    from tomatovision.estimators.pointcloud import remove_outliers_open3d

    rng = np.random.default_rng(3)
    for seed in range(6):
        frame, mask = scene((0.02 * seed - 0.05, 0.01, 0.3 + 0.05 * seed), noise=NOISE, seed=seed)
        box = box_mask(mask_bbox(mask), mask.shape)
        for region in (mask, box):
            pts = region_points(frame.depth, INTR, region)[:: 1 + seed]
            fly = pts[rng.choice(len(pts), 15)] * rng.uniform(0.8, 1.2, (15, 1))
            cloud = np.vstack([pts, fly, np.repeat(pts[:1], 25, axis=0)])
            assert np.array_equal(remove_outliers(cloud), remove_outliers_open3d(cloud))
    small = rng.normal(size=(20, 3))
    assert np.array_equal(remove_outliers(small), np.arange(20))
