"""sweep-3d: the label's end-effector sweep run on observed stem points (rendered hand-built scenes)."""
import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.estimators.approach_sweep import classify_approach_sweep, fruit_centre, stem_points
from tomatovision.synth.labels import approach_label
from tomatovision.depth_noise import DepthNoiseModel
from tomatovision.synth.render import render
from tomatovision.synth.scene import Fruit, Scene, Tube

INTR = CameraIntrinsics.from_model("d405")


def scene(tube_x: float, tube_z: float, r: float = 0.025) -> Scene:
    rot = np.stack([np.array([0.0, 1.0, 0.0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])], -1)
    f = Fruit(0, np.array([0.0, 0.0, 0.40]), rot, (r, r, r), "round", "red", np.array([0.7, 0.1, 0.1]),
              np.array([0.0, -1.0, 0.0]))
    pts = np.stack([np.full(60, tube_x), np.linspace(-0.08, 0.08, 60), np.full(60, tube_z)], -1)
    sc = Scene(fruits=[f], tubes=[Tube("peduncle", pts, 0.003, np.array([0.3, 0.5, 0.2]), 0)])
    sc.background_z = 0.9
    sc.light = dict(direction=np.array([0.2, -0.5, -1.0]), ambient=0.4, diffuse=0.7, specular=0.2,
                    shininess=30.0, camera_light=0.2)
    return sc


def observe(sc: Scene, camera: str, seed: int = 0):
    r = render(sc, INTR, DepthNoiseModel.for_camera(camera), np.random.default_rng(seed))
    fruit = r.object_ids == 0
    stem = r.object_ids == 1
    return fruit, stem, r.depth


@pytest.mark.parametrize("camera", ["ideal", "d405"])
@pytest.mark.parametrize("tube_x, tube_z, expected", [(-0.010, 0.365, "right"), (0.012, 0.365, "left"),
                                                      (-0.005, 0.445, "front"), (0.060, 0.370, "front")])
def test_sweep_matches_the_label_on_rendered_scenes(camera, tube_x, tube_z, expected):
    sc = scene(tube_x, tube_z)
    assert approach_label(sc.fruits[0], sc)[0] == expected  # the geometry says so
    fruit, stem, depth = observe(sc, camera)
    res = classify_approach_sweep(fruit, stem, depth, INTR)
    assert res.ok and res.label == expected


def test_fruit_centre_of_a_rendered_sphere():
    fruit, _, depth = observe(scene(0.2, 0.3), "ideal")
    c, r, ext = fruit_centre(fruit, depth, INTR)
    assert np.linalg.norm(c - [0, 0, 0.40]) < 0.0015 and r == pytest.approx(0.025, rel=0.08)
    assert ext["front"] == pytest.approx(0.025, abs=0.002)


def test_stem_points_lie_on_the_tube_centre_line():
    sc = scene(-0.01, 0.365)
    _, stem, depth = observe(sc, "ideal")
    pts, radii = stem_points(stem, depth, INTR)
    assert len(pts) > 50
    assert np.median(np.abs(pts[:, 2] - 0.365)) < 0.0015  # pushed back from the surface by about the radius
    assert np.median(radii) == pytest.approx(0.003, rel=0.35)


def test_flying_pixels_next_to_a_nearer_occluder_are_dropped():
    depth = np.full((40, 40), 0.46, np.float32)
    depth[:, :20] = 0.30  # an occluder on the left
    stem = np.zeros((40, 40), bool)
    stem[:, 20:26] = True
    depth[:, 20] = 0.35  # flying pixels: the stem's edge mixed with the occluder's depth
    intr = CameraIntrinsics(430, 430, 20, 20, 40, 40)
    pts, _ = stem_points(stem, depth, intr)
    assert pts[:, 2].min() > 0.45


def test_no_depth_is_a_clear_failure():
    fruit = np.zeros((50, 50), bool)
    fruit[10:30, 10:30] = True
    res = classify_approach_sweep(fruit, None, np.zeros((50, 50), np.float32), CameraIntrinsics(430, 430, 25, 25, 50, 50))
    assert not res.ok and res.label == "unknown" and "depth" in res.reason


def test_a_stem_over_the_fruit_without_depth_is_put_in_front_of_it():
    # a D435 below its 0.28 m minimum range: the stem crossing the fruit's face has no depth at all
    sc = scene(-0.002, 0.365)
    sc.fruits[0].center = np.array([0.0, 0.0, 0.40])
    fruit, stem, depth = observe(sc, "ideal")
    assert classify_approach_sweep(fruit, stem, depth, INTR).label != "front"
    holes = depth.copy()
    holes[stem] = 0.0
    res = classify_approach_sweep(fruit, stem, holes, INTR)
    assert res.ok and res.label != "front" and res.extra["n_occluding"] > 0
    assert classify_approach_sweep(fruit, stem, holes, INTR, occlusion=False).label == "front"


def test_flying_pixels_toward_a_hole_are_dropped():
    intr = CameraIntrinsics(430, 430, 20, 20, 40, 40)
    depth = np.zeros((40, 40), np.float32)
    stem = np.zeros((40, 40), bool)
    stem[:, 18:22] = True
    depth[stem] = 0.50
    depth[10, 18] = 0.36  # mixed toward the hole next to it: a phantom point 14 cm in front
    pts, _ = stem_points(stem, depth, intr)
    assert pts[:, 2].min() > 0.49


def test_the_margin_grows_with_the_camera_noise():
    from tomatovision.estimators.approach_sweep import noise_sigma

    d435 = CameraIntrinsics.from_model("d435")
    assert float(noise_sigma(0.9, d435)) == pytest.approx(0.81 * 0.08 / (383 * 0.05))
    assert float(noise_sigma(0.9, CameraIntrinsics.from_model("ideal"))) == 0.0


@pytest.mark.parametrize("camera", ["ideal", "d405", "d435"])
def test_stems_cleaned_on_their_box_as_on_the_whole_frame(camera):
    """observe_stems works on the stem mask's box grown by a margin: a stem pixel without depth in two opposite
    corners makes that box the whole frame, and every other pixel's result stays the same, bit for bit."""
    from tomatovision.estimators.approach_sweep import observe_stems

    for tube_x in (-0.01, 0.02):
        _, stem, depth = observe(scene(tube_x, 0.365), camera, seed=3)
        part = observe_stems(stem, depth, INTR)
        wide, d = stem.copy(), depth.copy()
        wide[0, 0] = wide[-1, -1] = True
        d[0, 0] = d[-1, -1] = 0.0
        whole = observe_stems(wide, d, INTR)
        assert len(whole) == len(part) + 2
        for name in ("rays", "z", "half_px"):
            assert np.array_equal(getattr(whole, name)[1:-1], getattr(part, name)), name


def test_row_median_is_numpy_s_nanmedian():
    from tomatovision.estimators.approach_sweep import _row_nanmedian

    rng = np.random.default_rng(0)
    vals = np.round(rng.normal(0.4, 0.01, (500, 49)), 4)  # ties
    vals[rng.random(vals.shape) < 0.6] = np.nan
    vals[:, 24] = 0.4
    assert np.array_equal(_row_nanmedian(vals), np.nanmedian(vals, axis=1))
