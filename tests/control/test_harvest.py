"""Harvesting episodes: PBVS, IBVS, HVSC (eqs. (3)-(13), sec. 3.4), the sleeve test and failure classes."""
from __future__ import annotations

import numpy as np
import pytest

from tomatovision.control.episode_factory import TrialConfig, make_episode, run_trial
from tomatovision.control.harvest import HarvestServo, make_controller
from tomatovision.control.ibvs import HarvestGoal
from tomatovision.control.pbvs import goal_from_measurement, rot_x
from tomatovision.control.scenarios import growth_angle_scenario
from tomatovision.control.sleeve import Sleeve


def test_hvsc_fuzzy_with_oracle_harvests_and_switches_in_order():
    cfg = TrialConfig("hvsc-fuzzy", perception="oracle")
    for k, var in enumerate(("30", "45", "60", "30", "45", "60")):
        sc, ep, out = run_trial(cfg, "growth-angle", var, 11, k)
        assert out.success, out.detail
        s = out.switch_times
        assert 0 < s["ibvs"] < s["cut"] < out.time_s
        assert out.final["pos_err_m"] < 0.003 and out.final["phi_err_deg"] < 3.5
        modes = [h.mode for h in ep.history]
        first = {m: modes.index(m) for m in ("pbvs", "ibvs", "cut")}
        assert first["pbvs"] < first["ibvs"] < first["cut"]
        assert out.harvest_time_s == pytest.approx(out.time_s + 1.5)


def test_all_controllers_harvest_with_the_fast_estimators():
    times = {}
    for name in ("pbvs", "ibvs", "ibvs-fuzzy", "hvsc"):
        cfg = TrialConfig(name)
        res = [run_trial(cfg, "growth-angle", v, 2, k)[2] for k, v in enumerate(("30", "60"))]
        assert all(r.success for r in res), [(name, r.detail) for r in res]
        times[name] = np.mean([r.time_s for r in res])
    # HVSC's point-to-point first phase is faster than IBVS all the way (the paper's motivation)
    assert times["hvsc"] < times["ibvs"]


def test_pbvs_goal_puts_the_target_at_the_operation_position():
    from tomatovision.camera import CameraIntrinsics
    from tomatovision.control.perception import fast_measurement
    from tomatovision.depth_noise import DepthNoiseModel

    sc = growth_angle_scenario(4, 2, 60.0)
    intr, noise = CameraIntrinsics.from_model("d435"), DepthNoiseModel.for_camera("d435")
    c, R = sc.world.target_in(sc.T_start)
    m = fast_measurement(c, R, sc.world.fruit.semi_axes, intr, noise, None, oracle=True)
    goal = HarvestGoal.centre_of(intr)
    T = sc.T_start @ goal_from_measurement(m, goal, intr)
    c2, R2 = sc.world.target_in(T)
    m2 = fast_measurement(c2, R2, sc.world.fruit.semi_axes, intr, noise, None, oracle=True)
    assert [m2.u, m2.v] == pytest.approx([goal.u0, goal.v0], abs=0.5)
    assert m2.zc == pytest.approx(goal.z_d, abs=1.5e-3)
    assert abs(m2.phi_deg) < 0.5 and abs(m2.theta_deg) < 0.5


def _episode(controller="hvsc-fuzzy", k=0, **kw):
    cfg = TrialConfig(controller, perception="oracle")
    sc = growth_angle_scenario(0, k, 45.0)
    ep = make_episode(cfg, sc, 0)
    return sc, HarvestServo(ep.arm, ep.camera, ep.controller, **kw)


def test_failures_are_classified():
    _, ep = _episode(T_max=0.5)
    out = ep.run()
    assert not out.success and out.failure == "timeout" and "not reached" in out.detail
    _, ep = _episode(sleeve=Sleeve(width=0.02))
    out = ep.run()
    assert out.failure == "missed" and "opening" in out.detail and out.final["margin_x_m"] < 0
    _, ep = _episode(sleeve=Sleeve(tol_phi_deg=0.1))
    out = ep.run()
    assert out.failure == "missed" and "deg from the sleeve" in out.detail
    # a camera turned away from the plant never sees the target
    sc, ep = _episode()
    T = sc.T_start.copy()
    T[:3, :3] = T[:3, :3] @ rot_x(np.pi / 2)
    ep.arm.set_camera(T)
    out = ep.run()
    assert out.failure == "lost" and "lost from view" in out.detail and out.time_s < 1.0


def test_short_render_mode_episode():
    cfg = TrialConfig("hvsc-fuzzy", mode="render", record_truth=True)
    sc = growth_angle_scenario(0, 0, 30.0)
    ep = make_episode(cfg, sc, 0)
    ep = HarvestServo(ep.arm, ep.camera, ep.controller, T_max=0.4, record_truth=True)
    out = ep.run()
    assert out.failure == "timeout" and len(ep.history) == 12  # 0.4 s at 30 Hz
    h = ep.arrays()
    assert np.all(np.isfinite(h["errors"])) and np.all([s.ok for s in ep.history])
    # perception in the loop: the estimators' centroid is within 2 px of the truth
    assert np.abs(h["errors"][:, :2] - h["errors_true"][:, :2]).max() < 2.0
    # the arm moved toward the target: |e1| and |e2| shrank
    assert np.abs(h["errors_true"][-1, :2]).sum() < np.abs(h["errors_true"][0, :2]).sum()


def test_unknown_controller():
    with pytest.raises(ValueError, match="unknown harvesting controller"):
        make_controller("mpc", None, None, 0.03)
