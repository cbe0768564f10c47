"""Cramér–Rao noise floor of the fruit centre, validated by Monte Carlo sphere fits."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.conventions import axis_from_phi_theta
from tomatovision.estimators import estimate_position, noise_floor
from tomatovision.estimators.noise_floor import ellipsoid_quadric, ray_ellipsoid
from tomatovision.frame import RGBDFrame
from tomatovision.labels import FruitLabel
from tomatovision.depth_noise import DepthNoiseModel

INTR = CameraIntrinsics.from_model("d405")
D405 = DepthNoiseModel.for_camera("d405")


def label(center, semi_axes, axis=(0.0, 1.0, 0.0)) -> FruitLabel:
    r = float(np.prod(semi_axes) ** (1 / 3))
    return FruitLabel(1, tuple(center), tuple(semi_axes), tuple(axis), 0.0, 0.0, "front", "I", 1.0,
                      float(np.linalg.norm(center)), r)


def test_monte_carlo_sphere_fit_reaches_the_bound():
    center, r = (0.02, -0.01, 0.5), 0.02
    nf = noise_floor(label(center, (r, r, r)), INTR, D405)
    hits = ray_ellipsoid(center, (r, r, r), (0, 1, 0), INTR)
    sel = hits.mask & (hits.cos_incidence >= D405.grazing_cos)
    assert nf.ok and nf.n_pixels == int(sel.sum())
    rng = np.random.default_rng(0)
    rgb = np.zeros((INTR.height, INTR.width, 3), np.uint8)

    def trial(residual):
        z = np.where(sel, hits.depth + rng.normal(0.0, D405.sigma_z(hits.depth)), 0.0).astype(np.float32)
        res = estimate_position(RGBDFrame(rgb, z, INTR), mask=sel, method="sphere-lsq", residual=residual,
                                loss="linear", outlier_removal=False, fit_points=None)  # the bound: all points
        assert res.ok, res.reason
        return 1000.0 * (np.asarray(res.center) - center)

    e = np.array([trial("ray") for _ in range(150)])
    rmse = math.sqrt(float((e ** 2).sum(1).mean()))
    med = float(np.median(np.linalg.norm(e, axis=1)))
    assert rmse == pytest.approx(nf.rmse_mm, rel=0.15)  # measured 0.192 vs CRB 0.195 mm
    assert med == pytest.approx(nf.median_mm, rel=0.15)
    assert np.allclose(e.std(0), nf.sd_xyz_mm, rtol=0.25)
    # orthogonal-distance residuals ignore that the noise is along the rays: biased far above the bound
    e_n = np.array([trial("normal") for _ in range(20)])
    assert math.sqrt(float((e_n ** 2).sum(1).mean())) > 3.0 * nf.rmse_mm  # measured ~1.4 mm


def test_derivatives_match_finite_differences():
    center = np.array([0.01, 0.02, 0.4])
    semi = np.array([0.03, 0.02, 0.022])
    axis = axis_from_phi_theta(30, 25)
    hits = ray_ellipsoid(center, semi, axis, INTR)
    inner = hits.mask & (hits.cos_incidence > 0.5)
    rays = hits.rays[inner]
    m = ellipsoid_quadric(semi, axis)
    n = (hits.depth[inner][:, None] * rays - center) @ m
    nr = (n * rays).sum(-1)
    h = 1e-6
    for k in range(3):
        dc = np.zeros(3)
        dc[k] = h
        fd = (ray_ellipsoid(center + dc, semi, axis, INTR).depth[inner]
              - ray_ellipsoid(center - dc, semi, axis, INTR).depth[inner]) / (2 * h)
        assert np.allclose(fd, n[:, k] / nr, rtol=1e-4, atol=1e-6)
    fd = (ray_ellipsoid(center, semi * (1 + h), axis, INTR).depth[inner]
          - ray_ellipsoid(center, semi * (1 - h), axis, INTR).depth[inner]) / (2 * h)
    assert np.allclose(fd, 1.0 / nr, rtol=1e-4, atol=1e-6)  # dz/ds at s = 1


def test_bound_scales_with_noise_and_shrinks_with_pixels():
    lab = label((0.0, 0.0, 0.35), (0.03, 0.03, 0.03))
    base = noise_floor(lab, INTR, D405)
    assert base.rmse_mm == pytest.approx(0.0436, rel=0.02)  # r = 30 mm at 0.35 m: sigma_z = 1.26 mm, 4281 px
    sx, sy, sz = base.sd_xyz_mm
    assert sx == pytest.approx(sy, rel=1e-3) and sz > 2 * sx  # depth trades off against the unknown size
    twice = noise_floor(lab, INTR, DepthNoiseModel.for_camera("d405", scale=2.0))
    assert twice.rmse_mm == pytest.approx(2 * base.rmse_mm, rel=1e-9)
    assert twice.median_mm == pytest.approx(2 * base.median_mm, rel=1e-6)
    assert 0.6 < base.median_mm / base.rmse_mm < 0.9
    v, u = np.mgrid[: INTR.height, : INTR.width]
    half = u < INTR.cx  # the left half of the fruit is visible
    part = noise_floor(lab, INTR, D405, mask=half)
    assert part.n_pixels < 0.55 * base.n_pixels and part.rmse_mm > 1.3 * base.rmse_mm


def test_ellipsoid_label_and_degenerate_cases():
    lab = label((0.05, 0.0, 0.4), (0.025, 0.035, 0.034), axis_from_phi_theta(20, 40))
    nf = noise_floor(lab, INTR, D405)
    assert nf.ok and nf.n_pixels > 1000 and 0.0 < nf.median_mm < nf.rmse_mm < 1.0
    ideal = noise_floor(lab, INTR, DepthNoiseModel.for_camera("ideal"))
    assert ideal.ok and (ideal.rmse_mm, ideal.median_mm) == (0.0, 0.0) and "ideal" in ideal.reason
    few = np.zeros((INTR.height, INTR.width), bool)
    few[240, 350:353] = True
    r = noise_floor(lab, INTR, D405, mask=few)
    assert not r.ok and r.n_pixels <= 3 and math.isfinite(r.rmse_mm)
    behind = label((0.0, 0.0, -0.5), (0.03, 0.03, 0.03))  # behind the camera: nothing visible
    assert not noise_floor(behind, INTR, D405).ok
    with pytest.raises(ValueError, match="mask"):
        noise_floor(lab, INTR, D405, mask=few[:10])
