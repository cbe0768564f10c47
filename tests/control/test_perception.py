"""Fast-mode measurement model: exact silhouette geometry, and agreement with the estimators on a render."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.control.perception import fast_measurement, frame_measurement
from tomatovision.control.projection import outline, ray_depth
from tomatovision.geometry import quadric_matrix
from tomatovision.conventions import axis_from_phi_theta
from tomatovision.frame import RGBDFrame
from tomatovision.depth_noise import DepthNoiseModel
from tomatovision.synth.render import render
from tomatovision.synth.scene import Fruit, Scene

INTR = CameraIntrinsics.from_model("d435")


def _rot(phi, theta):
    ax = axis_from_phi_theta(phi, theta)
    r = np.cross(ax, [1.0, 0, 0])
    r /= np.linalg.norm(r)
    return np.stack([ax, r, np.cross(ax, r)], -1)


def test_sphere_outline_is_the_exact_circle():
    c = np.array([0.0, 0.0, 0.5])
    r = 0.03
    ol = outline(c, np.eye(3) / r**2, INTR)
    # the silhouette of a sphere on the axis is a circle of radius f r / sqrt(z^2 - r^2)
    assert ol.center == pytest.approx([INTR.cx, INTR.cy], abs=1e-9)
    assert ol.semi[0] == pytest.approx(INTR.fx * r / math.sqrt(0.5**2 - r**2), rel=1e-9)
    assert ol.semi[1] == pytest.approx(ol.semi[0], rel=1e-9)
    z = ray_depth(np.array([[INTR.cx, INTR.cy], [INTR.cx + 2 * ol.semi[0], INTR.cy]]), c, np.eye(3) / r**2, INTR)
    assert z[0] == pytest.approx(0.47) and np.isnan(z[1])


def test_outline_points_lie_on_the_silhouette():
    c, R, axes = np.array([0.06, -0.04, 0.4]), _rot(40, 20), (0.02, 0.013, 0.012)
    M = quadric_matrix(R, axes)
    ol = outline(c, M, INTR)
    t = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    rim = ol.points(np.stack([np.cos(t), np.sin(t)], -1))
    assert np.all(np.isfinite(ray_depth(ol.points(0.99 * np.stack([np.cos(t), np.sin(t)], -1)), c, M, INTR)))
    assert np.all(np.isnan(ray_depth(ol.points(1.01 * np.stack([np.cos(t), np.sin(t)], -1)), c, M, INTR)))
    assert rim.shape == (16, 2)


def _single_fruit_frame(c, R, axes):
    sc = Scene(fruits=[Fruit(0, c, R, axes, "cherry", "red", np.array([0.7, 0.08, 0.05]), R[:, 0])],
               background_z=1.2, light={"direction": np.array([0.3, -0.8, -0.5]), "ambient": 0.4, "diffuse": 0.7,
                                         "specular": 0.1, "shininess": 30.0, "camera_light": 0.2})
    r = render(sc, INTR, DepthNoiseModel.for_camera("ideal"), np.random.default_rng(0))
    return RGBDFrame(r.rgb, r.depth, INTR), r.object_ids == 0


def test_fast_model_agrees_with_the_estimators_on_a_render():
    c, R, axes = np.array([0.04, 0.02, 0.40]), _rot(30, 12), (0.019, 0.013, 0.0125)
    frame, mask = _single_fruit_frame(c, R, axes)
    ref = frame_measurement(frame, mask, method="cap-mean")
    fast = fast_measurement(c, R, axes, INTR, DepthNoiseModel.for_camera("ideal"), None, method="cap-mean")
    assert ref.ok and fast.ok
    assert [fast.u, fast.v] == pytest.approx([ref.u, ref.v], abs=0.7)
    assert fast.zc == pytest.approx(ref.zc, abs=1.5e-3)
    assert fast.phi_deg == pytest.approx(ref.phi_deg, abs=3.0)
    assert fast.theta_deg == pytest.approx(ref.theta_deg, abs=3.0)
    assert np.linalg.norm(fast.center - ref.center) < 2.5e-3
    assert fast.area_px == pytest.approx(mask.sum(), rel=0.05)


def test_oracle_features_are_the_truth():
    c, R, axes = np.array([0.04, 0.02, 0.40]), _rot(-50, 8), (0.019, 0.013, 0.0125)
    m = fast_measurement(c, R, axes, INTR, DepthNoiseModel.for_camera("d435"), None, oracle=True)
    assert [m.u, m.v] == pytest.approx(list(INTR.project(c)))
    assert m.phi_deg == pytest.approx(-50.0) and m.theta_deg == pytest.approx(8.0)
    assert m.center == pytest.approx(c)


def test_noise_follows_the_depth_model():
    c, R, axes = np.array([0.0, 0.0, 0.6]), _rot(0, 0), (0.015, 0.015, 0.015)
    noise = DepthNoiseModel.for_camera("d405")
    rng = np.random.default_rng(3)
    z1 = np.array([fast_measurement(c, R, axes, INTR, noise, rng).z1 for _ in range(400)])
    clean = fast_measurement(c, R, axes, INTR, noise, None).z1
    # z1 is a 5x5 median: sigma_z / 5 * 1.2533
    assert z1.std() == pytest.approx(float(noise.sigma_z(clean)) * 1.2533 / 5, rel=0.15)
    assert z1.mean() == pytest.approx(clean, abs=3 * z1.std() / 20)


def test_out_of_view_and_out_of_range_fail_cleanly():
    R, axes = _rot(0, 0), (0.015, 0.015, 0.015)
    noise = DepthNoiseModel.for_camera("d435")  # min_z 0.28 m
    m = fast_measurement(np.array([5.0, 0.0, 0.5]), R, axes, INTR, noise, None)
    assert not m.ok and "not in view" in m.reason
    m = fast_measurement(np.array([0.0, 0.0, 0.2]), R, axes, INTR, noise, None)
    assert not m.ok and "depth" in m.reason
    m = fast_measurement(np.array([0.0, 0.0, -0.5]), R, axes, INTR, noise, None)
    assert not m.ok
    with pytest.raises(ValueError, match="fast mode supports"):
        fast_measurement(np.array([0.0, 0.0, 0.5]), R, axes, INTR, noise, None, method="sphere-lsq")
