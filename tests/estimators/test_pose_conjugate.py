"""conjugate pose: silhouette moments + depth gradient recover a known axis on rendered ellipsoids."""
import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.conventions import axial_diff_deg, axis_from_phi_theta
from tomatovision.estimators.pose import estimate_pose
from tomatovision.estimators.pose_conjugate import AMBIGUOUS_WEAK
from tomatovision.depth_noise import DepthNoiseModel
from tomatovision.synth.render import render
from tomatovision.synth.scene import Fruit, Scene

INTR = CameraIntrinsics.from_model("d405")


def rendered(phi, theta, semi_axes, center=(0.0, 0.0, 0.35), camera="ideal", seed=0):
    axis = axis_from_phi_theta(phi, theta)
    t = np.cross(axis, [0.3, 0.1, 1.0])
    t /= np.linalg.norm(t)
    rot = np.stack([axis, t, np.cross(axis, t)], -1)
    f = Fruit(0, np.asarray(center, float), rot, semi_axes, "cherry", "red", np.array([0.7, 0.1, 0.1]), -axis)
    sc = Scene(fruits=[f], background_z=0.9, light=dict(direction=np.array([0.1, 0.2, -1.0]), ambient=0.5,
                                                        diffuse=0.5, specular=0.0, shininess=20.0, camera_light=0.2))
    r = render(sc, INTR, DepthNoiseModel.for_camera(camera), np.random.default_rng(seed))
    return r.object_ids == 0, r.depth


@pytest.mark.parametrize("phi, theta", [(0, 0), (30, 25), (-40, -30), (15, 50), (60, 10)])
@pytest.mark.parametrize("shape", [(0.020, 0.014, 0.014), (0.016, 0.024, 0.024)], ids=["prolate", "oblate"])
@pytest.mark.parametrize("fit, tol", [("inversion", 3.0), ("grid", 5.0)])
def test_known_axis_noise_free(phi, theta, shape, fit, tol):
    # the closed-form inversion is exact without noise; the grid fit (the default) trades a little of that for
    # robustness where the silhouette is near round (its relief scale is set on noisy frames)
    mask, depth = rendered(phi, theta, shape)
    r = estimate_pose(mask, depth, INTR, theta_mode="conjugate", conjugate_kwargs={"theta_fit": fit})
    if not r.ok:  # 10 deg on this prolate: a slope of 0.09, below the floor, against the hanging prior: refused
        assert (phi, theta, shape[0] > shape[1]) == (60, 10, True) and r.reason == AMBIGUOUS_WEAK
        return
    assert axial_diff_deg(r.phi_deg, phi) < 2.0
    assert abs(r.theta_deg - theta) < tol
    assert r.spheroid["hypothesis"] == ("prolate" if shape[0] > shape[1] else "oblate")


def test_off_axis_fruit_is_perspective_correct():
    mask, depth = rendered(20, 30, (0.020, 0.014, 0.014), center=(0.12, -0.08, 0.35))
    r = estimate_pose(mask, depth, INTR, theta_mode="conjugate")
    assert axial_diff_deg(r.phi_deg, 20) < 2.5 and abs(r.theta_deg - 30) < 3.5


def test_with_d405_noise():
    errs = []
    for seed in range(5):
        mask, depth = rendered(25, 30, (0.020, 0.014, 0.014), camera="d405", seed=seed)
        r = estimate_pose(mask, depth, INTR, theta_mode="conjugate")
        errs.append((axial_diff_deg(r.phi_deg, 25), abs(r.theta_deg - 30)))
    phi_e, theta_e = np.mean(errs, axis=0)
    assert phi_e < 2.0 and theta_e < 5.0


def test_paper_theta_underestimates_what_conjugate_recovers():
    mask, depth = rendered(0, 30, (0.020, 0.014, 0.014))
    paper = estimate_pose(mask, depth, INTR, theta_mode="metric")
    ours = estimate_pose(mask, depth, INTR, theta_mode="conjugate")
    assert paper.theta_deg < 22 and abs(ours.theta_deg - 30) < 3


def test_too_little_depth_is_a_clear_failure():
    mask, depth = rendered(0, 0, (0.020, 0.014, 0.014))
    r = estimate_pose(mask, np.zeros_like(depth), INTR, theta_mode="conjugate")
    assert not r.ok and r.reason and r.phi_deg == 0.0
