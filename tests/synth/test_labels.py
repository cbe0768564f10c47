"""Labels from hand-built scenes: the approach sweep, the category and the visible fraction."""
import math

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.synth import meshes
from tomatovision.synth.labels import approach_label, category, silhouette_area
from tomatovision.synth.scene import Fruit, Scene, Tube


def fruit_at(center, r=0.025, ped_dir=(0.0, -1.0, 0.0)):
    rot = np.stack([np.array([0.0, 1.0, 0.0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])], -1)
    return Fruit(0, np.asarray(center, float), rot, (r, r, r), "round", "red", np.array([0.7, 0.1, 0.1]),
                 np.asarray(ped_dir, float) / np.linalg.norm(ped_dir))


def scene_with(f, *tubes):
    sc = Scene(fruits=[f])
    for pts in tubes:
        sc.tubes.append(Tube("peduncle", np.asarray(pts, float), 0.003, np.zeros(3), 0))
    return sc


def vertical_tube(x, z, y0=-0.08, y1=0.08):
    return np.stack([np.full(30, x), np.linspace(y0, y1, 30), np.full(30, z)], -1)


def test_peduncle_crossing_in_front_on_the_left_gives_right():
    f = fruit_at([0.0, 0.0, 0.40])
    label, gaps = approach_label(f, scene_with(f, vertical_tube(-0.010, 0.365)))
    assert gaps["front"] < 0.040
    assert label == "right"


def test_peduncle_crossing_in_front_on_the_right_gives_left():
    f = fruit_at([0.0, 0.0, 0.40])
    label, _ = approach_label(f, scene_with(f, vertical_tube(+0.012, 0.365)))
    assert label == "left"


def test_peduncle_behind_the_fruit_gives_front():
    f = fruit_at([0.0, 0.0, 0.40])
    label, gaps = approach_label(f, scene_with(f, vertical_tube(-0.005, 0.445)))
    assert label == "front"
    assert gaps["front"] == 1.0  # nothing in the swept region at all


def test_peduncle_on_top_going_up_leaves_front_free():
    f = fruit_at([0.0, 0.0, 0.40])
    top = meshes.bezier([0, -0.025, 0.40], [0.0, -0.04, 0.40], [0.0, -0.07, 0.41], 20)
    assert approach_label(f, scene_with(f, top))[0] == "front"


def test_front_and_both_sides_blocked():
    f = fruit_at([0.0, 0.0, 0.40])
    horizontal = np.stack([np.linspace(-0.2, 0.2, 80), np.zeros(80), np.full(80, 0.365)], -1)
    assert approach_label(f, scene_with(f, horizontal))[0] == "blocked"


def test_lateral_direction_is_across_the_line_of_sight():
    f = fruit_at([0.15, 0.0, 0.30])  # off-axis: "left" is perpendicular to the line of sight
    from tomatovision.sweep import approach_directions

    d = approach_directions(f.center)
    los = f.center / np.linalg.norm(f.center)
    assert abs(d["left"] @ los) < 1e-9 and d["left"][0] > 0.85
    assert np.allclose(d["right"], -d["left"])


@pytest.mark.parametrize("ped, expected", [((0, -0.3, -1), "I"), ((1, -0.2, 0), "II"), ((0, -0.3, 1), "III")])
def test_category_from_peduncle_direction(ped, expected):
    f = fruit_at([0.0, 0.0, 0.40], ped_dir=ped)
    cat, alpha = category(f)
    assert cat == expected
    assert 0 <= alpha <= 180


def test_silhouette_area_of_a_sphere_matches_the_projected_disc():
    intr = CameraIntrinsics.from_model("d405")
    f = fruit_at([0.0, 0.0, 0.40], r=0.03)
    # a sphere of radius r at distance d projects to a disc of angular radius asin(r/d)
    rad_px = intr.fx * math.tan(math.asin(0.03 / 0.40))
    assert silhouette_area(f, intr) == pytest.approx(math.pi * rad_px**2, rel=0.02)


def test_a_sparsely_sampled_stem_still_blocks():
    f = fruit_at([0.0, 0.0, 0.40])
    sparse = np.array([[-0.5, 0.0, 0.37], [0.5, 0.0, 0.37]])  # two vertices 1 m apart, crossing in front
    label, gaps = approach_label(f, scene_with(f, sparse))
    assert gaps["front"] < 0.01 and label == "blocked"


def test_resample_spacing_and_end_points():
    from tomatovision.synth.labels import resample

    p = resample(np.array([[0.0, 0, 0], [0.01, 0, 0], [0.01, 0.005, 0]]), 0.002)
    assert np.allclose(p[0], 0) and np.allclose(p[-1], [0.01, 0.005, 0])
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() <= 0.002 + 1e-12
