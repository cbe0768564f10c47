"""IBVS: interaction matrix (eq. (4)), harvesting errors and PD laws, and the literature's standard tests."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.control.arm import FreeCamera, exp_twist
from tomatovision.control.ibvs import (ConstantGains, HarvestGoal, HarvestIBVS, default_gains, harvest_errors,
                                       interaction_matrix)
from tomatovision.control.perception import fast_measurement
from tomatovision.control.points import PointServo
from tomatovision.control.scenarios import ibvs_literature_starts, square_target
from tomatovision.conventions import axis_from_phi_theta
from tomatovision.depth_noise import DepthNoiseModel

INTR = CameraIntrinsics.from_model("d435")


def test_interaction_matrix_matches_finite_differences():
    f = 383.0
    P = np.array([0.05, -0.03, 0.4])
    u, v = f * P[0] / P[2], f * P[1] / P[2]
    L = interaction_matrix(u, v, P[2], f)
    dt = 1e-6
    for j in range(6):
        xi = np.zeros(6)
        xi[j] = 1.0
        T = exp_twist(xi, dt)  # camera moves by T; the point in the new camera frame is T^-1 P
        Pn = T[:3, :3].T @ (P - T[:3, 3])
        du = (f * Pn[0] / Pn[2] - u) / dt
        dv = (f * Pn[1] / Pn[2] - v) / dt
        assert [du, dv] == pytest.approx(L[:, j], rel=1e-4, abs=1e-3)


def _fruit(phi=20.0, theta=10.0, c=(0.03, -0.02, 0.45)):
    ax = axis_from_phi_theta(phi, theta)
    r = np.cross(ax, [1.0, 0, 0])
    r /= np.linalg.norm(r)
    return np.asarray(c, float), np.stack([ax, r, np.cross(ax, r)], -1), (0.018, 0.013, 0.013)


def test_harvest_errors_follow_eqs_5_to_8():
    c, R, axes = _fruit()
    m = fast_measurement(c, R, axes, INTR, DepthNoiseModel.for_camera("d435"), None, oracle=True)
    g = HarvestGoal(320.0, 240.0, 0.37, 0.0, 0.0)
    e = harvest_errors(m, g)
    u, v = INTR.project(c)
    assert e[:2] == pytest.approx([u - 320.0, v - 240.0])
    assert e[2] == pytest.approx(0.37 - m.zc)
    assert e[3] == pytest.approx(-10.0, abs=1e-9) and e[4] == pytest.approx(-20.0, abs=1e-9)


def _servo(ctrl, c, R, axes, steps, dt=1 / 30):
    """Free camera servoing on a static fruit with oracle features; returns the error history."""
    cam = FreeCamera(np.eye(4), dt=dt)
    hist = []
    noise = DepthNoiseModel.for_camera("ideal")
    for _ in range(steps):
        T = cam.T
        Ti = np.linalg.inv(T)
        m = fast_measurement(Ti[:3, :3] @ c + Ti[:3, 3], Ti[:3, :3] @ R, axes, INTR, noise, None, oracle=True)
        cmd = ctrl.command(m)
        hist.append(cmd.errors)
        cam.step(cmd.twist)
    return np.array(hist)


def test_pd_law_gives_the_papers_error_dynamics():
    """eq. (10): de1 = -(f/z) kp1 / (1 + (f/z) kd1) e1; eq. (14): de3 = -kp3 / (1 - kd3) e3."""
    c, R, axes = _fruit(phi=0.0, theta=0.0, c=(0.05, 0.0, 0.45))
    g = HarvestGoal.centre_of(INTR, z_d=0.37)
    gains = default_gains(INTR, 0.45, rate=1.5)
    ctrl = HarvestIBVS(INTR, g, gains, align_px=1e9, decouple=False, alpha=1.0)
    h = _servo(ctrl, c, R, axes, 40)
    z = c[2]
    rate1 = (INTR.fx / z) * gains.kp[0] / (1 + (INTR.fx / z) * gains.kd[0])
    t = np.arange(len(h)) / 30
    k = 20
    assert h[k, 0] / h[0, 0] == pytest.approx(math.exp(-rate1 * t[k]), rel=0.08)
    rate3 = gains.kp[2] / (1 - gains.kd[2])
    # depth changes the e1 rate (f/z) but e3 is exact: first-order decay
    assert h[k, 2] / h[0, 2] == pytest.approx(math.exp(-rate3 * t[k]), rel=0.1)


@pytest.mark.parametrize("fuzzy", [False, True])
def test_harvest_ibvs_converges_on_all_five_errors(fuzzy):
    c, R, axes = _fruit(phi=35.0, theta=12.0)
    ctrl = HarvestIBVS(INTR, HarvestGoal.centre_of(INTR), default_gains(INTR, fuzzy=fuzzy))
    h = _servo(ctrl, c, R, axes, 240)
    assert np.abs(h[0]).max() > 10
    assert np.all(np.abs(h[-1]) <= [2.0, 2.0, 0.003, 1.5, 1.5]), h[-1]


def test_constant_gains_have_their_values():
    g = ConstantGains(np.arange(5.0), np.ones(5))
    kp, kd = g.gains(np.zeros(5), np.zeros(5))
    assert kp == pytest.approx(np.arange(5.0)) and kd == pytest.approx(np.ones(5))


def _literature(name, depth="current", T_max=8.0):
    P, Td = square_target()
    ep = PointServo(FreeCamera(ibvs_literature_starts()[name]), P, Td, CameraIntrinsics.from_model("ideal"),
                    depth=depth, T_max=T_max)
    return ep, ep.run()


@pytest.mark.parametrize("name", ["translation", "rotation+translation"])
def test_classic_ibvs_converges_from_the_standard_starts(name):
    ep, out = _literature(name)
    assert out.success, out.detail
    assert out.final["max_err_px"] <= 1.0
    assert np.abs(ep.arrays()["cam_pos"][-1]).max() < 0.005  # back at the desired pose


def test_classic_ibvs_fails_for_a_rotation_of_pi_about_the_optical_axis():
    """The classic failure (Chaumette 1998): with L at the current depths the camera retreats along its axis."""
    ep, out = _literature("rotation-pi", T_max=4.0)
    assert not out.success and out.failure == "timeout"
    z = ep.arrays()["cam_pos"][:, 2]
    assert z.min() < -3.0  # retreated more than 3 m from the 0.6 m target in 4 s
    ep2, out2 = _literature("rotation-pi", depth="desired", T_max=4.0)
    assert not out2.success and out2.failure == "lost"  # with L at the goal it moves forward past the points


def test_literature_starts_on_the_ur5(ur5):
    """The same test on the arm: the translation start converges; for the rotation of pi the camera backs off
    to the arm's reach and the features do not converge."""
    from tomatovision.control.arm import home_camera_pose
    from tomatovision.control.pbvs import transl

    P, _ = square_target()
    Td = home_camera_pose("ur5") @ transl([0.0, 0.0, 0.2])
    Pw = P @ Td[:3, :3].T + Td[:3, 3]
    starts = ibvs_literature_starts()
    intr = CameraIntrinsics.from_model("ideal")
    ur5.set_camera(Td @ starts["translation"])
    out = PointServo(ur5, Pw, Td, intr, T_max=8.0).run()
    assert out.success and np.linalg.norm(ur5.camera_pose()[:3, 3] - Td[:3, 3]) < 0.005
    ur5.set_camera(Td @ starts["rotation-pi"])
    ep = PointServo(ur5, Pw, Td, intr, T_max=8.0)
    out = ep.run()
    assert not out.success and out.final["max_err_px"] > 10
    assert out.final["mean_depth_m"] > 1.0  # retreated from 0.6 m
