"""Soft-gripper primitives (eqs. (1)-(7)), the cup model, and the three procedures."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tomatovision.control.arm import home_camera_pose
from tomatovision.control.cup import SoftCup
from tomatovision.control.episode_factory import TrialConfig, run_trial
from tomatovision.control.grasp import b2va_view, direction, from2vec, grasp_pose, l2va_view


def test_dir_is_the_unit_direction():
    assert direction([1, 2, 3], [1, 2, 5]) == pytest.approx([0, 0, 1])
    with pytest.raises(ValueError):
        direction([1, 1, 1], [1, 1, 1])


@pytest.mark.parametrize("a,b", [([0, 0, 1], [1, 0, 0]), ([0.3, -0.2, 0.9], [-0.5, 0.7, 0.1]),
                                 ([0, 0, 1], [0, 0, 1]), ([0, 0, 1], [0, 0, -1])])
def test_from2vec_rotates_a_onto_b_about_a_cross_b(a, b):
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    R = from2vec(a, b)
    assert R @ a == pytest.approx(b, abs=1e-12)
    assert R.T @ R == pytest.approx(np.eye(3), abs=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
    ax = np.cross(a, b)
    if np.linalg.norm(ax) > 1e-9:
        assert R @ ax == pytest.approx(ax, abs=1e-12)  # the axis is a x b
        assert math.acos((np.trace(R) - 1) / 2) == pytest.approx(math.acos(np.clip(a @ b, -1, 1)), abs=1e-9)


def test_l2va_view_is_on_the_line_of_sight_looking_at_the_target():
    T0 = home_camera_pose("ur10e")
    t_T = T0[:3, 3] + T0[:3, :3] @ np.array([0.15, -0.05, 0.5])
    T1 = l2va_view(T0, t_T, 0.2)
    v = direction(T0[:3, 3], t_T)
    assert T1[:3, 3] == pytest.approx(t_T - 0.2 * v)  # eq. (2)
    assert T1[:3, 2] == pytest.approx(v)  # eq. (3): optical axis toward the target
    assert np.cross(T1[:3, 3] - T0[:3, 3], v) == pytest.approx(np.zeros(3), abs=1e-12)


def test_b2va_view_looks_up_from_below_and_grasp_pose_along_v():
    T0 = home_camera_pose("ur10e")
    t_T = np.array([-1.0, -0.1, 0.5])
    T1 = b2va_view(T0, t_T, 0.2)
    assert T1[:3, 3] == pytest.approx([-1.0, -0.1, 0.3])  # eq. (4)
    assert T1[:3, 2] == pytest.approx([0, 0, 1])  # eq. (5)
    G = grasp_pose(T1, t_T, [0, 0, 1], 0.01)
    assert G[:3, 3] == pytest.approx([-1.0, -0.1, 0.49]) and G[:3, 2] == pytest.approx([0, 0, 1])  # eqs. (6), (7)


def _cup_case(offset, v=(1.0, 0.0, 0.0), gap=math.inf):
    R = np.eye(3)
    c = np.zeros(3)
    return SoftCup().grasp(c, R, (0.027, 0.027, 0.027), c - np.asarray(offset, float), v, stem_gap_m=gap)


def test_cup_model():
    # rho = 37 - 27 + 3 = 13 mm of free capture radius along the line of sight (v = +x)
    assert _cup_case([0, 0.005, 0])[0]
    ok, why, info = _cup_case([0, 0.015, 0])
    assert not ok and info["rho_m"] == pytest.approx(0.013) and "outside" in why
    ok, why, _ = _cup_case([0, 0.006, 0], gap=0.01)  # a stem in the swept cylinder: pushed along the LoS
    assert not ok and "pushed away (stem" in why
    assert _cup_case([0, 0.003, 0], gap=0.01)[0]  # a centred approach still envelops it
    ok, why, _ = _cup_case([-0.015, 0.006, 0.0])  # TCP 15 mm past the centre and 6 mm off axis: pushed away
    assert not ok and "overshoot" in why
    assert _cup_case([-0.005, 0.006, 0.0])[0]  # 5 mm past is tolerated
    ok, why, _ = _cup_case([0.02, 0.0, 0.0])  # stopped 20 mm short
    assert not ok and "short" in why
    # from below (v = +z): gravity helps -- 15 mm off axis is caught, a stem above does not matter
    assert _cup_case([0.015, 0.0, 0.0], v=(0.0, 0.0, 1.0), gap=0.0)[0]
    assert not _cup_case([0.0, 0.015, 0.0], v=(1.0, 0.0, 0.0))[0]
    ok, why, _ = _cup_case([0.0, 0.0, -0.04], v=(0.0, 0.0, 1.0))
    assert not ok and "through" in why
    big = SoftCup().grasp(np.zeros(3), np.eye(3), (0.04, 0.04, 0.04), np.zeros(3), (1, 0, 0), stem_gap_m=1.0)
    assert not big[0] and "larger than the cup" in big[1]


@pytest.mark.parametrize("proc", ["l1va", "l2va", "b2va"])
def test_procedures_grasp_with_oracle_perception(proc):
    cfg = TrialConfig(proc, perception="oracle")
    for k, var in enumerate(("center", "lateral")):
        sc, ep, out = run_trial(cfg, "grasp", var, 5, k)
        assert out.success, (var, out.detail)
        assert out.final["d_perp_m"] < 0.003 and out.final["est_err_m"] < 1e-6
        phases = set(out.switch_times)
        assert "grasp" in phases and ("observe1" in phases) == (proc != "l1va")
        if proc == "b2va":
            assert out.final["from_below"]


def _grasp_trial(turn_away: bool = False):
    from tomatovision.control.episode_factory import make_episode
    from tomatovision.control.scenarios import build

    sc = build("grasp", "center", 5, 0)
    if turn_away:  # the camera half a turn about its y axis: the target behind it
        sc.T_start = sc.T_start @ np.diag([-1.0, 1.0, -1.0, 1.0])
    return sc, make_episode(TrialConfig("l1va", perception="oracle"), sc, 5)


def test_a_lost_grasp_records_whether_the_target_was_in_view():
    """A grasp lost with the target behind the camera is ``out of view``, not a perception miss: GraspServo
    records ``in_view`` as HarvestServo does (without it the row's in_view is None, read as ``missed fruit``)."""
    from tomatovision.control.evaluate import trial_row

    sc, ep = _grasp_trial(turn_away=True)
    out = ep.run()
    assert out.failure == "lost" and out.final["in_view"] is False
    row = trial_row(0, "center", sc, out)
    assert row["in_view"] is False and row["cause"] == "out of view"


def test_a_grasp_stopped_at_a_joint_limit_times_out_on_the_joint_limit(monkeypatch):
    """A grasp move whose arm stays stopped at a joint limit times out with ``limit_steps`` counted
    (``joint limit``, not ``time limit``)."""
    from tomatovision.control.arm import StepInfo
    from tomatovision.control.evaluate import trial_row

    sc, ep = _grasp_trial()
    monkeypatch.setattr(ep.arm, "step", lambda twist: StepInfo(np.zeros(6), 1.0, True))  # the arm never moves
    out = ep.run()
    assert out.failure == "timeout" and "arm limits" in out.detail
    assert out.final["limit_steps"] > 0
    row = trial_row(0, "center", sc, out)
    assert row["limit_steps"] == out.final["limit_steps"] and row["cause"] == "joint limit"
