"""sweep-3d: a peduncle that disappears behind a fruit is continued to that fruit's surface (continue_behind)."""
import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.depth_noise import DepthNoiseModel
from tomatovision.estimators.approach_sweep import (_points, classify_approach_sweep, continue_behind, fruit_centre,
                                                    observe_stems)
from tomatovision.synth.render import render
from tomatovision.synth.scene import Fruit, Scene, Tube

C, R = np.array([0.0, 0.0, 0.40]), 0.025


def scene(start, direction, length=0.06) -> Scene:
    """A fruit at C and one straight peduncle from ``start`` along ``direction``."""
    rot = np.stack([np.array([0.0, 1.0, 0.0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])], -1)
    f = Fruit(0, C, rot, (R, R, R), "round", "red", np.array([0.7, 0.1, 0.1]), np.array([0.0, -1.0, 0.0]))
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    pts = np.asarray(start, float) + np.linspace(0.0, length, 40)[:, None] * d
    sc = Scene(fruits=[f], tubes=[Tube("peduncle", pts, 0.003, np.array([0.3, 0.5, 0.2]), 0)])
    sc.background_z = 0.9
    sc.light = dict(direction=np.array([0.2, -0.5, -1.0]), ambient=0.4, diffuse=0.7, specular=0.2,
                    shininess=30.0, camera_light=0.2)
    return sc


def observe(sc: Scene, camera: str):
    intr = CameraIntrinsics.from_model(camera)
    r = render(sc, intr, DepthNoiseModel.for_camera(camera), np.random.default_rng(0))
    fruit, ped = r.object_ids == 0, r.object_ids == 1
    obs = observe_stems(ped, r.depth, intr)
    c, rad, _ = fruit_centre(fruit, r.depth, intr)
    return intr, fruit, ped, r.depth, obs, [(fruit, c, rad)]


UP_BACK = np.array([0.0, -1.0, 1.0]) / np.sqrt(2)  # from the centre: up the image and away from the camera
CALYX = C + R * UP_BACK


@pytest.mark.parametrize("camera", ["ideal", "d435"])
def test_a_peduncle_hidden_behind_its_fruit_is_continued_to_the_calyx(camera):
    # radial from the calyx on the fruit's upper back: hidden behind the fruit for its first ~15 mm, then visible
    intr, fruit, ped, depth, obs, fruits = observe(scene(CALYX, UP_BACK), camera)
    out = continue_behind(obs, ped, fruits, depth, intr)
    assert out.hidden is not None and len(out) > len(obs) and not out.hidden[:len(obs)].any()
    hid = out.hidden
    pts, _ = _points(out.rays[hid], out.z[hid], out.half_px[hid], out.f)
    # on the true (hidden) centre line, within a few mm, and reaching the calyx
    rel = pts - C
    off = np.linalg.norm(rel - np.outer(rel @ UP_BACK, UP_BACK), axis=1)
    assert np.median(off) < 0.003 and off.max() < 0.006
    assert np.linalg.norm(pts - CALYX, axis=1).min() < 0.004
    assert (rel @ UP_BACK).max() < 0.045  # it starts where the visible stub ends, not beyond it
    # the occlusion order leaves the continued points behind the fruit
    res = classify_approach_sweep(fruit, None, depth, intr, points=out)
    base = classify_approach_sweep(fruit, None, depth, intr, points=obs)
    assert res.ok and res.extra["n_occluding"] == base.extra["n_occluding"]


def test_a_peduncle_in_front_of_the_fruit_is_not_continued():
    # from the calyx on the fruit's upper front toward the camera: seen over the fruit's face, nothing hidden
    intr, fruit, ped, depth, obs, fruits = observe(scene(C + R * np.array([0, -0.6, -0.8]), [0, -0.6, -0.8]), "d435")
    assert (ped & ~fruit).any()
    out = continue_behind(obs, ped, fruits, depth, intr)
    assert out is obs and out.hidden is None


def test_a_stem_far_behind_the_fruit_is_not_attached_to_it():
    # a vertical stem 10 cm behind the fruit, seen above and below it: not this fruit's peduncle (> max_m)
    intr, fruit, ped, depth, obs, fruits = observe(scene([0.0, -0.09, 0.50], [0, 1, 0], length=0.18), "d435")
    assert out_is_unchanged(continue_behind(obs, ped, fruits, depth, intr), obs)
    assert len(continue_behind(obs, ped, fruits, depth, intr, max_m=0.12)) > len(obs)  # only the reach stops it


def out_is_unchanged(out, obs) -> bool:
    return out is obs and out.hidden is None


def test_predict_and_review_continue_peduncles_as_evaluate_does():
    """estimators.fruit.stem_observation (what predict and the review page use) continues a peduncle hidden
    behind a fruit, as evaluate approach does; without a peduncle mask it leaves the stems as observed."""
    from tomatovision.estimators.fruit import stem_observation
    from tomatovision.frame import RGBDFrame

    intr, fruit, ped, depth, obs, fruits = observe(scene(CALYX, UP_BACK), "d435")
    frame = RGBDFrame(np.zeros((*depth.shape, 3), np.uint8), depth, intr)
    got = stem_observation(frame, ped, peduncle_mask=ped, fruit_masks=[fruit])
    want = continue_behind(obs, ped, fruits, depth, intr)
    assert len(got) == len(want) > len(obs) and got.hidden.sum() == want.hidden.sum()
    assert len(stem_observation(frame, ped, fruit_masks=[fruit])) == len(obs)
