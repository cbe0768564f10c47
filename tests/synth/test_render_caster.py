"""The ray-casting scene built once and cast from a camera pose, and windows of the image (render mode of the
control simulation): the same pixels as a full render from the scene moved into the camera frame."""
import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.control.arm import rigid_inv
from tomatovision.control.scenarios import growth_angle_scenario
from tomatovision.depth_noise import DepthNoiseModel
from tomatovision.synth.render import Caster, render

INTR = CameraIntrinsics.from_model("d435")


@pytest.fixture(scope="module")
def posed():
    sc = growth_angle_scenario(0, 1, 45.0)
    T = sc.T_start.copy()
    T[:3, 3] += [0.01, -0.02, 0.03]
    return sc.world, T


def test_posed_caster_matches_a_render_of_the_moved_scene(posed):
    world, T = posed
    noise = DepthNoiseModel.for_camera("ideal")
    ref = render(world.scene_in(T), INTR, noise, np.random.default_rng(0))
    caster = Caster(world.scene)
    r = render(world.scene_in(T), INTR, noise, np.random.default_rng(0), caster=caster,
               T_scene_cam=rigid_inv(world.T_base_ref) @ T)
    assert r.objects == ref.objects
    assert (r.object_ids != ref.object_ids).mean() < 1e-4
    same = (r.object_ids == ref.object_ids) & (ref.object_ids >= 0)
    assert np.abs(r.depth_clean[same] - ref.depth_clean[same]).max() < 1e-5
    assert np.abs(r.rgb.astype(int) - ref.rgb).max() <= 2


def test_a_window_is_the_full_render_cut_out(posed):
    world, T = posed
    caster = Caster(world.scene)
    Tr = rigid_inv(world.T_base_ref) @ T
    sc = world.scene_in(T)
    noise = DepthNoiseModel.for_camera("d435")
    full = render(sc, INTR, noise, np.random.default_rng(1), caster=caster, T_scene_cam=Tr)
    x0, y0, w, h = 288, 176, 160, 128
    win = render(sc, INTR, noise, np.random.default_rng(1), caster=caster, T_scene_cam=Tr, roi=(x0, y0, w, h))
    assert win.rgb.shape == (h, w, 3) and win.depth.shape == (h, w)
    assert np.array_equal(win.object_ids, full.object_ids[y0:y0 + h, x0:x0 + w])
    assert np.array_equal(win.depth_clean, full.depth_clean[y0:y0 + h, x0:x0 + w])
    # noise and holes are drawn for the window itself: on the plant about as many holes as in that part of the
    # full render (the background's brightness is drawn per render)
    hit = win.object_ids >= 0
    assert abs((win.depth[hit] > 0).mean() - (full.depth[y0:y0 + h, x0:x0 + w][hit] > 0).mean()) < 0.1
    with pytest.raises(ValueError, match="not inside"):
        render(sc, INTR, noise, np.random.default_rng(1), caster=caster, T_scene_cam=Tr, roi=(600, 0, 64, 64))


def test_render_without_a_caster_is_unchanged(posed):
    """No caster, no window: the generator's path (the dataset fingerprints depend on it) casts as before."""
    world, T = posed
    sc = world.scene_in(T)
    noise = DepthNoiseModel.for_camera("d435")
    a = render(sc, INTR, noise, np.random.default_rng(2))
    b = render(sc, INTR, noise, np.random.default_rng(2), caster=Caster(sc))
    for k in ("rgb", "depth", "depth_clean", "object_ids"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
