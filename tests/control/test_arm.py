"""Arm kinematics and resolved-rate motion."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from tomatovision.control.arm import (ARM_SPECS, Arm, FreeCamera, exp_twist, home_camera_pose, pose_error,
                                      rigid_inv)
from tomatovision.control.pbvs import rot_x, rot_z, transl


def test_control_imports_without_roboticstoolbox():
    code = ("import sys, tomatovision.control, tomatovision.cli.control, tomatovision.control.evaluate;"
            "print(any(m.startswith('roboticstoolbox') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_ur10e_matches_published_dh_table(ur10e):
    # at q = 0 (standard DH) the flange is at x = a2 + a3, y = -(d4 + d6), z = d1 - d5
    T = ur10e.flange_pose(np.zeros(6))
    assert T[:3, 3] == pytest.approx([-0.6127 - 0.57155, -(0.17415 + 0.11655), 0.1807 - 0.11985], abs=1e-9)


def test_ur5_is_the_toolbox_dh_model(ur5):
    import roboticstoolbox as rtb

    q = np.array([0.2, -1.3, 1.1, -0.5, 1.2, 0.3])
    assert ur5.flange_pose(q) == pytest.approx(rtb.models.DH.UR5().fkine(q).A, abs=1e-12)


def test_camera_jacobian_matches_finite_differences(ur5):
    q = np.array([0.1, -1.9, 1.8, -0.2, 1.5, 3.0])
    J = ur5.camera_jacobian(q)
    T0 = ur5.camera_pose(q)
    h = 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        tw = pose_error(T0, ur5.camera_pose(q + dq)) / h
        assert tw == pytest.approx(J[:, j], abs=1e-5)


def test_home_pose_reachable_and_ik_round_trip(ur5, ur10e):
    for arm in (ur5, ur10e):
        T = home_camera_pose(arm.model)
        arm.set_camera(T)
        assert arm.camera_pose() == pytest.approx(T, abs=1e-5)


def test_step_follows_a_twist_within_speed_limits(ur5):
    ur5.set_camera(home_camera_pose("ur5"))
    T0 = ur5.camera_pose().copy()
    for _ in range(30):  # 1 s at 30 Hz, 5 cm/s forward and 0.2 rad/s about the optical axis
        info = ur5.step([0.0, 0.0, 0.05, 0.0, 0.0, 0.2])
        assert np.all(np.abs(info.qd) <= np.asarray(ARM_SPECS["ur5"]["qd_max"]) + 1e-9)
    d = pose_error(T0, ur5.camera_pose())
    # the acceleration limit costs a little at the start; the direction is exact
    assert d[2] == pytest.approx(0.05, abs=0.004)
    assert d[5] == pytest.approx(0.2, abs=0.016)
    assert np.abs(d[[0, 1, 3, 4]]).max() < 2e-3


def test_joint_speed_limit_scales_a_fast_twist(ur5):
    ur5.set_camera(home_camera_pose("ur5"))
    ur5.qdd_max = None
    try:
        info = ur5.step([0.0, 0.0, 0.0, 0.0, 0.0, 50.0])  # saturated to w_max = 1 rad/s
        assert np.abs(info.qd).max() <= math.pi + 1e-9
        ur5.w_max = 100.0
        info = ur5.step([0.0, 0.0, 0.0, 0.0, 0.0, 50.0])
        assert info.scaled < 1.0 and np.abs(info.qd).max() == pytest.approx(math.pi, rel=1e-9)
    finally:
        ur5.qdd_max, ur5.w_max = 6.0, 1.0


def test_position_limit_stops_the_joint():
    arm = Arm("ur5", q0=np.array([0.0, -1.9, 1.9, 0.0, 1.57, 2 * math.pi - 0.01]), qdd_max=None)
    for _ in range(10):
        info = arm.step([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # rotating wrist 3 into its +2 pi limit
    assert info.at_limit
    assert arm.q[5] <= 2 * math.pi + 1e-12


def test_free_camera_integrates_exactly():
    cam = FreeCamera(np.eye(4), dt=0.1)
    for _ in range(10):
        cam.step([0.1, 0.0, 0.0, 0.0, 0.0, math.pi / 2])
    # a constant body twist traces a circular arc: after 1 s, 90 deg turned, at radius v / w
    r = 0.1 / (math.pi / 2)
    assert cam.T[:3, 3] == pytest.approx([r, r, 0.0], abs=1e-9)
    assert cam.T[:3, :3] == pytest.approx(rot_z(math.pi / 2), abs=1e-12)


def test_pose_error_and_exp_twist_are_inverse():
    T = transl([0.1, -0.2, 0.3]) @ np.block([[rot_x(0.4) @ rot_z(-0.7), np.zeros((3, 1))], [np.zeros((1, 3)), 1]])
    xi = pose_error(np.eye(4), T)
    T2 = exp_twist(np.r_[np.linalg.solve(_V(xi[3:]), xi[:3]), xi[3:]], 1.0)
    assert T2 == pytest.approx(T, abs=1e-9)
    assert rigid_inv(T) @ T == pytest.approx(np.eye(4), abs=1e-12)


def _V(w):
    th = np.linalg.norm(w)
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    return np.eye(3) + (1 - np.cos(th)) / th**2 * W + (th - np.sin(th)) / th**3 * W @ W


def test_unknown_model_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown arm model"):
        Arm("ur3")
