"""Greenhouse conditions (control/greenhouse.py): the swinging truss, the leaf, depth faults, their validation,
and the failure causes read from a trial's record (evaluation.control.attribute)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.control.episode_factory import TrialConfig, run_trial
from tomatovision.control.greenhouse import DepthFaults, Greenhouse, PlantMotion, greenhouse_from
from tomatovision.control.perception import fast_measurement
from tomatovision.depth_noise import DepthNoiseModel
from tomatovision.evaluation.control import attribute, causes, median_ci

AXES = (0.016, 0.012, 0.012)
R_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # growth axis along the image's v


def test_the_truss_swings_as_a_damped_pendulum():
    m = PlantMotion(np.array([0.0, 0.0, 0.1]), 0.1, 0.08, [(0.0, 0.01, np.array([1.0, 0, 0]), "cos")],
                    (0.0, 0.3, 0.0, np.array([0.0, 1, 0])))
    w = math.sqrt(9.81 / 0.1)
    T = 2 * math.pi / (w * math.sqrt(1 - 0.08**2))
    assert m.displacement(0.0)[0] == pytest.approx(0.01)
    assert m.displacement(T)[0] == pytest.approx(0.01 * math.exp(-0.08 * w * T), rel=1e-6)  # 60 % after 1 period
    P = m.pose(0.0)
    assert np.allclose(P[:3, :3] @ m.pivot + P[:3, 3], m.pivot)  # it turns about the pivot
    fruit = P[:3, :3] @ np.zeros(3) + P[:3, 3]  # the fruit, 0.1 m below the pivot, moves by the displacement
    assert fruit[0] == pytest.approx(0.01, rel=2e-3) and abs(fruit[2]) < 1e-3
    kicked = PlantMotion(m.pivot, 0.1, 0.08, [(1.0, 0.01, np.array([0.0, 1, 0]), "sin")], m.sway)
    assert np.allclose(kicked.displacement(0.9), 0) and kicked.displacement(1.0 + T / 4)[1] > 0.008


def test_a_leaf_hides_part_of_the_fruit_and_moves_its_centroid():
    intr = CameraIntrinsics.from_model("d435")
    noise = DepthNoiseModel.for_camera("d435")
    c = np.array([0.0, 0.0, 0.4])
    rng = np.random.default_rng(0)
    free = fast_measurement(c, R_DOWN, AXES, intr, noise, rng)
    leaf = (np.array([0.0, 0.014, 0.35]), np.array([0.0, 0.0, -1.0]), 0.015)  # covers the fruit's lower part
    part = fast_measurement(c, R_DOWN, AXES, intr, noise, np.random.default_rng(0), leaf=leaf)
    assert part.ok and part.extra == {"occluded": True}
    assert part.v < free.v - 3  # the visible mask's centroid moves up, away from the leaf
    hidden = fast_measurement(c, R_DOWN, AXES, intr, noise, rng, leaf=(np.array([0, 0, 0.35]), leaf[1], 0.04))
    assert not hidden.ok and hidden.reason == "target occluded"
    assert fast_measurement(c, R_DOWN, AXES, intr, noise, None, leaf=leaf, oracle=True).extra == {}


def test_depth_faults_holes_glare_bursts_and_mixed_pixels():
    intr = CameraIntrinsics.from_model("d435")
    noise = DepthNoiseModel.for_camera("d435")
    c = np.array([0.0, 0.0, 0.4])
    holes = DepthFaults(1.0, 0.0, (3, 3), 0.0, (0.02, 0.2))
    assert fast_measurement(c, R_DOWN, AXES, intr, noise, np.random.default_rng(1), faults=holes).reason == \
        "no valid depth on the target"
    fly = DepthFaults(0.0, 0.0, (3, 3), 1.0, (0.1, 0.1))
    m = fast_measurement(c, R_DOWN, AXES, intr, noise, np.random.default_rng(1), faults=fly)
    assert abs(m.theta_deg) < 5  # both feature points 0.1 m farther: z1 - z2 unchanged ...
    one = DepthFaults(0.0, 0.0, (3, 3), 0.5, (0.1, 0.1))
    thetas = [fast_measurement(c, R_DOWN, AXES, intr, noise, np.random.default_rng(s), faults=one).theta_deg
              for s in range(20)]
    assert max(abs(t) for t in thetas) > 60  # ... one of them: theta flips, as a mask edge on background does
    g = DepthFaults(0.0, 1.0, (3, 3), 0.0, (0.02, 0.2))
    rng = np.random.default_rng(0)
    assert [g.glare(rng) for _ in range(3)] == [True] * 3


def test_greenhouse_values_are_checked_with_their_names():
    with pytest.raises(ValueError, match=r"greenhouse.hole_frac must be in \[0, 1\]"):
        Greenhouse(hole_frac=1.5)
    with pytest.raises(ValueError, match="greenhouse.pendulum_m must be a .low, high. pair"):
        Greenhouse(pendulum_m=(0.2, 0.1))
    with pytest.raises(ValueError, match="unknown greenhouse key 'wind'"):
        greenhouse_from({"wind": 3})
    with pytest.raises(ValueError, match="conditions must be one of"):
        TrialConfig("pbvs", conditions="desert")
    assert greenhouse_from({"time_limit_s": 8, "pendulum_m": [0.1, 0.1]}).pendulum_m == (0.1, 0.1)
    assert greenhouse_from("lab") is None


@pytest.mark.parametrize("text, field, what", [
    ('conditions = "desert"', "control.conditions", "'lab' or 'greenhouse'"),
    ('model = "two-stag"', "control.model", "unknown model 'two-stag'"),
    ("model_trials = 0", "control.model_trials", "greater than or equal to 1"),
    ('model_controllers = ["hvsc-fuzy"]', "control.model_controllers", "unknown controller 'hvsc-fuzy'"),
])
def test_bad_control_keys_name_the_file_and_the_key(tmp_path, text, field, what):
    from tomatovision.pipeline import ConfigError, load_config

    bad = tmp_path / "c.toml"
    bad.write_text(f'data = "x"\n[control]\ncontrollers = ["pbvs"]\n{text}\n')
    with pytest.raises(ConfigError) as e:
        load_config(bad)
    assert f"c.toml: {field}: " in str(e.value) and what in str(e.value)


def test_greenhouse_trials_are_deterministic():
    cfg = TrialConfig("hvsc-fuzzy", conditions="greenhouse")
    a = run_trial(cfg, "growth-angle", "45", 0, 1)
    b = run_trial(cfg, "growth-angle", "45", 0, 1)
    assert a[2].time_s == b[2].time_s and a[2].detail == b[2].detail and a[0].meta == b[0].meta
    assert a[0].meta["conditions"] == "greenhouse" and a[0].world.motion is not None


def _row(failure, **kw):
    return {"trial": 0, "success": 0, "failure": failure, "detail": kw.pop("detail", failure), **kw}


def test_failures_are_attributed_from_the_record():
    assert attribute({"success": 1, "failure": ""}) == ""
    assert attribute(_row("lost", in_view=True)) == "missed fruit"
    assert attribute(_row("lost", in_view=False)) == "out of view"
    assert attribute(_row("lost", in_view=False, est_axis_err_deg=40.0, est_pos_err_mm=3.0)) == "approach direction"
    assert attribute(_row("lost", in_view=False, est_axis_err_deg=4.0, est_pos_err_mm=30.0)) == "position error"
    assert attribute(_row("lost", in_view=False, est_axis_err_deg=4.0, est_pos_err_mm=3.0)) == "out of view"
    assert attribute(_row("timeout", limit_steps=4, blocked_by="axis")) == "joint limit"
    assert attribute(_row("timeout", limit_steps=0, blocked_by="position")) == "position error"
    assert attribute(_row("timeout", limit_steps=0, blocked_by="axis")) == "approach direction"
    assert attribute(_row("timeout", limit_steps=0, blocked_by="")) == "time limit"
    axis = dict(detail="axis 21.0 deg from the sleeve (> 15.0)", est_pos_err_mm=1.0, motion_mm=0.5,
                control_pos_mm=0.2)
    assert attribute(_row("missed", est_axis_err_deg=19, motion_axis_deg=2, control_axis_deg=1, **axis)) == \
        "approach direction"
    assert attribute(_row("missed", est_axis_err_deg=2, motion_axis_deg=18, control_axis_deg=1, **axis)) == \
        "fruit motion"
    pos = dict(detail="fruit outside the sleeve opening", est_axis_err_deg=30, motion_axis_deg=0, control_axis_deg=0)
    assert attribute(_row("missed", est_pos_err_mm=3, motion_mm=14, control_pos_mm=1, **pos)) == "fruit motion"
    assert attribute(_row("missed", est_pos_err_mm=12, motion_mm=4, control_pos_mm=1, **pos)) == "position error"
    assert attribute(_row("missed", est_err_mm=14.0)) == "position error"  # a grasp
    assert attribute(_row("missed", est_err_mm=3.0)) == "control"
    assert attribute(_row("missed", est_err_mm=9.0, est_pos_err_mm=2.0, motion_mm=8.9)) == "fruit motion"
    assert attribute(_row("missed", est_err_mm=9.0, est_pos_err_mm=6.0, motion_mm=4.0)) == "position error"
    with pytest.raises(ValueError, match="unknown failure 'crashed'"):
        attribute(_row("crashed"))
    rows = [_row("lost", in_view=True), _row("lost", in_view=True), _row("timeout"), {"success": 1, "failure": ""}]
    c = causes(rows)
    assert c["counts"] == {"missed fruit": 2, "time limit": 1} and c["perception_fraction"] == pytest.approx(2 / 3,
                                                                                                      abs=1e-4)


def test_median_time_interval_is_the_binomial_order_statistics():
    med, ci = median_ci(range(1, 11))  # n = 10: x(2), x(9)
    assert med == 5.5 and ci == [2.0, 9.0]
    assert median_ci([1.0, 2.0, 3.0]) == (2.0, None)  # too few for a 95 % interval
    assert median_ci([]) == (None, None)


def test_a_seeded_greenhouse_trial_point_to_point_pbvs_misses_and_hvsc_harvests():
    """Trial 26 (growth angle 60 deg, seed 0): PBVS fixes its goal from its first estimate, whose phi is about
    31 deg off (the leaf and a mixed pixel), and never re-measures the axis: the sleeve is 34 deg off the fruit,
    a miss attributed to the approach direction. HVSC's IBVS phase re-measures it and harvests."""
    from tomatovision.control.evaluate import trial_row

    rows = {}
    for ctrl in ("pbvs", "hvsc-fuzzy"):
        sc, _, out = run_trial(TrialConfig(ctrl, conditions="greenhouse"), "growth-angle", "60", 0, 26)
        rows[ctrl] = trial_row(26, "60", sc, out)
    p, h = rows["pbvs"], rows["hvsc-fuzzy"]
    assert p["failure"] == "missed" and p["cause"] == "approach direction"
    assert p["phi_err_deg"] == pytest.approx(34.0, abs=1.5) and p["est_axis_err_deg"] == pytest.approx(31.5, abs=1.5)
    assert p["motion_axis_deg"] < 3 and p["control_axis_deg"] < 1.5
    assert h["success"] == 1 and h["harvest_time_s"] == pytest.approx(8.37, abs=0.2)


def test_render_mode_draws_the_leaf_over_the_target():
    """Render mode: the leaf disc's pixels take its depth and leave the target's ground-truth mask."""
    from tomatovision.control.greenhouse import Leaf
    from tomatovision.control.scenarios import growth_angle_scenario
    from tomatovision.control.sim import CameraSim

    sc = growth_angle_scenario(0, 0, 30.0)
    intr = CameraIntrinsics.from_model("d435")
    noise = DepthNoiseModel.for_camera("d435")
    c, _ = sc.world.target_base()
    los = sc.T_start[:3, 3] - c
    los /= np.linalg.norm(los)

    def seen(leaf):
        sc.world.leaf = leaf
        cam = CameraSim(sc.world, intr, noise, mode="render", seed=0)
        m = cam.observe(sc.T_start)
        return m, int(cam.last_gt_mask.sum()), cam.last_frame

    free, n_free, _ = seen(None)
    up = np.array([0.0, 0.0, 1.0])
    part, n_part, frame = seen(Leaf(c + 0.05 * los - 0.012 * up, los, 0.012, 0.0, 0.5, 0.0, up))
    hidden, _, _ = seen(Leaf(c + 0.05 * los, los, 0.04, 0.0, 0.5, 0.0, up))
    assert free.ok and part.ok and 0 < n_part < 0.8 * n_free
    assert part.v < free.v - 2  # the lower part is hidden: the mask's centroid moves up
    from tomatovision.control.sim import LEAF_RGB

    leafy = np.all(frame.rgb == LEAF_RGB, axis=-1)
    assert leafy.sum() > 0.2 * n_free and float(np.median(frame.depth[leafy])) < free.zc - 0.03  # nearer
    assert not hidden.ok and hidden.reason == "target not detected"
