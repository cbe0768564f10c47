"""The world, scene transforms, scenarios and the render-mode camera."""
from __future__ import annotations

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.control.pbvs import rot_z, transl
from tomatovision.control.perception import fast_measurement
from tomatovision.control.scenarios import grasp_scenario, growth_angle_scenario, scenario_set
from tomatovision.control.sim import CameraSim, transform_scene
from tomatovision.conventions import axial_diff_deg
from tomatovision.depth_noise import DepthNoiseModel


def test_transform_scene_moves_every_part():
    sc = growth_angle_scenario(0, 0, 30.0).world.scene
    T = transl([0.1, -0.2, 0.3]) @ np.block([[rot_z(0.5), np.zeros((3, 1))], [np.zeros((1, 3)), 1.0]])
    out = transform_scene(sc, T)
    f, g = sc.fruits[0], out.fruits[0]
    assert g.center == pytest.approx(T[:3, :3] @ f.center + T[:3, 3])
    assert g.rotation == pytest.approx(T[:3, :3] @ f.rotation)
    assert out.tubes[0].points == pytest.approx(sc.tubes[0].points @ T[:3, :3].T + T[:3, 3])
    assert out.parts[0].verts == pytest.approx(sc.parts[0].verts @ T[:3, :3].T + T[:3, 3], abs=1e-6)
    assert sc.fruits[0].center == pytest.approx(f.center)  # the original is untouched


@pytest.mark.parametrize("angle", [30.0, 45.0, 60.0])
def test_growth_angle_scenario_shows_its_angle_at_the_start(angle):
    intr = CameraIntrinsics.from_model("d435")
    for k in range(3):
        sc = growth_angle_scenario(7, k, angle)
        c, R = sc.world.target_in(sc.T_start)
        m = fast_measurement(c, R, sc.world.fruit.semi_axes, intr, DepthNoiseModel.for_camera("d435"), None,
                             oracle=True)
        assert axial_diff_deg(abs(m.phi_deg), angle) < 3.0  # perspective tilts the axis a little
        assert sc.meta["start_depth_m"] == pytest.approx(c[2], abs=1e-9)
        assert 0.30 <= c[2] <= 0.50 and m.ok and not m.truncated
        assert sc.world.fruit.semi_axes[0] / sc.world.fruit.semi_axes[1] >= 1.2


def test_scenarios_are_deterministic_and_sets_cycle():
    a, b = grasp_scenario(3, 4, "lateral"), grasp_scenario(3, 4, "lateral")
    assert a.world.fruit.center == pytest.approx(b.world.fruit.center)
    assert a.T_start == pytest.approx(b.T_start)
    intr = CameraIntrinsics.from_model("d405")
    c, _ = a.world.target_in(a.T_start)
    assert 160 <= abs(intr.project(c)[0] - intr.cx) <= 220
    assert 0.35 <= np.linalg.norm(c) <= 0.60
    assert scenario_set("growth-angle", 5, 0) == [("30", 0), ("45", 1), ("60", 2), ("30", 3), ("45", 4)]
    with pytest.raises(ValueError, match="unknown scenario set"):
        scenario_set("orchard", 3, 0)


def test_render_mode_measures_the_target_like_the_fast_mode():
    sc = growth_angle_scenario(0, 1, 45.0)
    intr, noise = CameraIntrinsics.from_model("d435"), DepthNoiseModel.for_camera("d435")
    cam = CameraSim(sc.world, intr, noise, mode="render", seed=1)
    m = cam.observe(sc.T_start)
    f = CameraSim(sc.world, intr, noise, mode="fast", perception="oracle").observe(sc.T_start)
    assert m.ok and m.source == "estimators" and cam.last_frame is not None
    assert [m.u, m.v] == pytest.approx([f.u, f.v], abs=2.0)
    assert m.zc == pytest.approx(f.zc, abs=0.004)
    assert np.linalg.norm(m.center - f.center) < 0.006
    # the camera moved: the target is measured in the new frame
    T = sc.T_start @ transl([0.02, 0.0, 0.05])
    m2, f2 = cam.observe(T), CameraSim(sc.world, intr, noise, perception="oracle").observe(T)
    assert [m2.u, m2.v] == pytest.approx([f2.u, f2.v], abs=2.0)


def test_bad_modes_are_rejected():
    sc = growth_angle_scenario(0, 0, 30.0)
    intr, noise = CameraIntrinsics.from_model("d435"), DepthNoiseModel.for_camera("d435")
    with pytest.raises(ValueError, match="mode"):
        CameraSim(sc.world, intr, noise, mode="video")
    with pytest.raises(ValueError, match="perception"):
        CameraSim(sc.world, intr, noise, perception="magic")
    with pytest.raises(ValueError, match="needs --mode render"):
        CameraSim(sc.world, intr, noise, position_method="sphere-lsq")


def test_model_hook_segments_with_the_predicted_instance(monkeypatch):
    """--model NAME: tomatovision.models.get(NAME).predict(frame) gives the masks; the target is the instance
    overlapping the true target on the first frame, then the one nearest the tracked centroid."""
    import sys
    import types

    from tomatovision.instances import Instance, Instances

    holder = {}

    class Predictor:
        def __init__(self, with_target):
            self.with_target = with_target

        def predict(self, frame):
            inst = Instances(image_size=frame.depth.shape)
            decoy = np.zeros(frame.depth.shape, bool)
            decoy[:20, :20] = True
            inst.append(Instance.from_mask("fruit", decoy))
            if self.with_target:
                inst.append(Instance.from_mask("fruit", holder["cam"].last_gt_mask))
            return inst

    fake = types.ModuleType("tomatovision.models")
    fake.get = lambda name: Predictor(name == "good")
    monkeypatch.setitem(sys.modules, "tomatovision.models", fake)
    import tomatovision

    monkeypatch.setattr(tomatovision, "models", fake, raising=False)
    sc = growth_angle_scenario(0, 1, 45.0)
    intr, noise = CameraIntrinsics.from_model("d435"), DepthNoiseModel.for_camera("d435")
    for name, ok in (("good", True), ("blind", False)):
        cam = CameraSim(sc.world, intr, noise, mode="render", model=name, seed=1)
        holder["cam"] = cam
        m = cam.observe(sc.T_start)
        assert m.ok is ok, m.reason
    ref = CameraSim(sc.world, intr, noise, mode="render", seed=1).observe(sc.T_start)
    holder["cam"] = cam = CameraSim(sc.world, intr, noise, mode="render", model="good", seed=1)
    m = cam.observe(sc.T_start)
    assert [m.u, m.v] == pytest.approx([ref.u, ref.v], abs=1e-9)
    m2 = cam.observe(sc.T_start)  # second frame: tracked by centroid, the decoy is far away
    assert m2.ok and abs(m2.u - m.u) < 2.0
