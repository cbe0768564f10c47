"""Pose estimator (hybrid-visual-servo-cherry-tomato.txt eqs. (1), (2), (7)) on analytic ellipsoid depth maps."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.conventions import axial_diff_deg, axis_from_phi_theta
from tomatovision.estimators import estimate_pose
from tomatovision.estimators.noise_floor import ray_ellipsoid
from tomatovision.depth_noise import DepthNoiseModel

INTR = CameraIntrinsics.from_model("d405")
CHERRY = (0.03, 0.02, 0.02)  # prolate: 30 mm along the growth axis, 20 mm across


def render(center, semi_axes, phi, theta, noise=None, seed=0):
    hits = ray_ellipsoid(center, semi_axes, axis_from_phi_theta(phi, theta), INTR)
    depth = hits.depth.copy()
    if noise is not None:
        rng = np.random.default_rng(seed)
        depth[hits.mask] += rng.normal(0.0, noise.sigma_z(depth[hits.mask]))
        depth[hits.mask & (hits.cos_incidence < noise.grazing_cos)] = 0.0  # grazing holes
    return hits.mask, depth


POSES = [(0, 0), (40, 30), (-40, -30), (-40, 30), (40, -30), (20, -15), (0, 60)]


@pytest.mark.parametrize("center", [(0.0, 0.0, 0.3), (0.08, -0.05, 0.3)])
@pytest.mark.parametrize("phi,theta", POSES)
def test_spheroid_mode_recovers_axis(center, phi, theta):
    mask, depth = render(center, CHERRY, phi, theta)
    r = estimate_pose(mask, depth, INTR, theta_mode="spheroid")
    assert r.ok, r.reason
    assert axial_diff_deg(r.phi_deg, phi) < 1.0
    assert abs(r.theta_deg - theta) < 3.0
    assert r.spheroid["a"] == pytest.approx(0.03, abs=1e-3) and r.spheroid["b"] == pytest.approx(0.02, abs=1e-3)
    assert np.allclose(r.spheroid["center"], center, atol=1e-3)


@pytest.mark.parametrize("phi,theta", [(40, 30), (-40, -30), (0, 60)])
def test_spheroid_mode_with_d405_noise(phi, theta):
    mask, depth = render((0.03, 0.02, 0.3), CHERRY, phi, theta, DepthNoiseModel.for_camera("d405"), seed=3)
    r = estimate_pose(mask, depth, INTR, theta_mode="spheroid")
    assert r.ok and axial_diff_deg(r.phi_deg, phi) < 1.5 and abs(r.theta_deg - theta) < 3.0


def test_spheroid_mode_oblate_fruit():
    mask, depth = render((0.0, 0.0, 0.35), (0.025, 0.035, 0.035), 40, 30)  # growth axis is the short one
    r = estimate_pose(mask, depth, INTR, theta_mode="spheroid")
    assert r.spheroid["hypothesis"] == "oblate"
    assert axial_diff_deg(r.phi_deg, 40) < 1.0 and abs(r.theta_deg - 30) < 3.0
    assert axial_diff_deg(r.phi_image_deg, 40) > 80  # eq. (1) finds the long transverse direction


@pytest.mark.parametrize("phi", [0, 25, -40, 60])
def test_eq1_phi_in_plane_axis(phi):
    mask, depth = render((0.0, 0.0, 0.3), CHERRY, phi, 0)
    r = estimate_pose(mask, depth, INTR)
    assert r.ok and axial_diff_deg(r.phi_deg, phi) < 1.0 and r.phi_deg == r.phi_image_deg
    assert r.p1[1] >= r.p2[1]  # P1 is the lower point
    assert abs(r.theta_deg) < 1.5  # no tilt, symmetric ends


def test_eq1_with_literal_argmax_endpoints_is_coarser():
    errs = {m: max(axial_diff_deg(estimate_pose(*render((0, 0, 0.3), CHERRY, phi, 0), INTR, endpoints=m).phi_deg,
                                  phi) for phi in (0, 25, -40)) for m in ("paper", "refined")}
    assert errs["refined"] < 1.0 < errs["paper"]


def test_eq2_underestimates_theta_as_predicted():
    """Grazing end points: tan(theta_hat) = (a^2 - b^2) sin cos / (a^2 cos^2 + b^2 sin^2) (module doc)."""
    a, b, th = 0.03, 0.02, math.radians(30)
    pred = math.degrees(math.atan((a * a - b * b) * math.sin(th) * math.cos(th)
                                  / (a * a * math.cos(th) ** 2 + b * b * math.sin(th) ** 2)))  # 15.6 deg
    mask, depth = render((0.0, 0.0, 0.3), CHERRY, 0, 30)
    r = estimate_pose(mask, depth, INTR)
    assert r.theta_mode == "metric" and r.theta_deg == r.theta_modes["metric"]
    assert abs(r.theta_deg - pred) < 2.5 and r.theta_deg < 20
    assert abs(r.theta_modes["eq2-pixels"]) < 0.1  # metres over pixels: theta collapses to ~0
    assert r.z1 > r.z2  # the lower end is farther for theta > 0
    # phi = 0: eq. (7) and the metric length agree
    assert r.theta_modes["eq7"] == pytest.approx(r.theta_modes["metric"], abs=0.2)


def test_eq7_differs_from_metric_when_axis_is_inclined():
    mask, depth = render((0.0, 0.0, 0.3), CHERRY, 50, 30)
    r = estimate_pose(mask, depth, INTR, theta_mode="eq7")
    m = r.theta_modes
    assert r.theta_deg == m["eq7"] and abs(m["eq7"]) > abs(m["metric"]) + 3  # |v1 - v2| < in-plane length
    du, dv = r.p1[0] - r.p2[0], r.p1[1] - r.p2[1]
    assert r.l_m == pytest.approx(r.zc * abs(dv) / INTR.fy)
    assert estimate_pose(mask, depth, INTR).l_m == pytest.approx(r.zc * math.hypot(du / INTR.fx, dv / INTR.fy))


def test_horizontal_axis_wraps_to_plus_90():
    mask, depth = render((0.0, 0.0, 0.3), CHERRY, 90, 0)
    r = estimate_pose(mask, depth, INTR)
    assert r.ok and axial_diff_deg(r.phi_deg, 90) < 1.0 and -90 < r.phi_deg <= 90


def test_depth_holes_near_edge_are_skipped():
    mask, depth = render((0.0, 0.0, 0.3), CHERRY, 0, 30)
    v, u = np.nonzero(mask)
    d = depth.copy()
    far = np.abs(v - v.mean()) > 0.8 * (v.max() - v.mean())
    d[v[far], u[far]] = 0.0  # no depth on the outer 20 % at both ends of the fruit
    r = estimate_pose(mask, d, INTR)
    assert r.ok and d[int(round(r.sample1[1])), int(round(r.sample1[0]))] > 0
    assert d[int(round(r.sample2[1])), int(round(r.sample2[0]))] > 0
    assert r.sample1[1] < r.p1[1] - 5 and r.z1 > r.z2


def test_degenerate_inputs_are_not_ok_and_finite():
    z = np.zeros((INTR.height, INTR.width))
    empty = np.zeros(z.shape, bool)
    r = estimate_pose(empty, z, INTR)
    assert not r.ok and "empty" in r.reason and (r.phi_deg, r.theta_deg) == (0.0, 0.0)
    tiny = empty.copy()
    tiny[100:102, 100:102] = True  # 4 contour points
    r = estimate_pose(tiny, z + 0.3, INTR)
    assert not r.ok and "< 5" in r.reason
    mask, _ = render((0.0, 0.0, 0.3), CHERRY, 20, 10)
    for mode in ("metric", "spheroid"):
        r = estimate_pose(mask, z, INTR, theta_mode=mode)  # no valid depth
        assert not r.ok and "depth" in r.reason and math.isfinite(r.phi_deg) and math.isfinite(r.theta_deg)
    r = estimate_pose(mask, np.full(z.shape, np.nan), INTR)
    assert not r.ok
    r = estimate_pose(mask, z[:10], INTR)
    assert not r.ok and "shape" in r.reason


def test_fruit_cut_by_border_is_finite():
    center = ((20 - INTR.cx) * 0.3 / INTR.fx, 0.0, 0.3)  # centre 20 px from the left image edge
    mask, depth = render(center, CHERRY, 30, 20)
    assert mask[:, 0].any()
    for mode in ("metric", "spheroid"):
        r = estimate_pose(mask, depth, INTR, theta_mode=mode)
        assert r.truncated
        assert all(math.isfinite(x) for x in (r.phi_deg, r.theta_deg, r.zc))
        assert -90 < r.phi_deg <= 90 and -90 <= r.theta_deg <= 90
