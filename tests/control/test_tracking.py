"""Render mode's window, the mask carried by the camera's motion, the detector's crop scale and the per-process
model cache (control/tracking.py), and a render-mode camera that uses them."""
import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.control import tracking
from tomatovision.control.pbvs import transl
from tomatovision.control.scenarios import growth_angle_scenario
from tomatovision.control.sim import CameraSim
from tomatovision.depth_noise import DepthNoiseModel
from tomatovision.instances import Instance, Instances

INTR = CameraIntrinsics.from_model("d435")


def test_roi_around_keeps_the_box_inside_the_image():
    x0, y0, w, h = tracking.roi_around((400, 230, 35, 40), (640, 480))
    assert (w, h) == (160, 160) and x0 <= 400 and x0 + w >= 435 and y0 <= 230 and y0 + h >= 270
    x0, y0, w, h = tracking.roi_around((620, 470, 30, 20), (640, 480))  # at the corner: shifted inside
    assert x0 + w == 640 and y0 + h == 480
    assert tracking.roi_around((0, 0, 600, 450), (640, 480)) == (0, 0, 640, 480)
    m = np.zeros((160, 160), bool)
    m[50:60, 0:10] = True
    assert tracking.touches_inner_edge(m, (100, 0, 160, 160), (640, 480))
    assert not tracking.touches_inner_edge(m, (0, 0, 160, 160), (640, 480))  # the image's own border


def test_ego_homography_moves_a_mask_like_the_camera():
    T0 = np.eye(4)
    assert np.allclose(tracking.ego_homography(INTR.K, T0, T0, 0.4), np.eye(3))
    # camera 1 cm to the right: a point at 0.4 m moves fx * 0.01 / 0.4 px to the left
    Hm = tracking.ego_homography(INTR.K, T0, transl([0.01, 0.0, 0.0]), 0.4)
    p = Hm @ np.array([320.0, 240.0, 1.0])
    assert p[0] / p[2] == pytest.approx(320.0 - INTR.fx * 0.01 / 0.4) and p[1] / p[2] == pytest.approx(240.0)
    mask = np.zeros((40, 40), bool)
    mask[10:20, 15:25] = True  # in a window at (300, 200)
    out = tracking.warp_mask(mask, (300, 200), Hm, (280, 190, 64, 64))
    ys, xs = np.nonzero(out)
    assert out.sum() == mask.sum()
    assert xs.min() == pytest.approx(300 + 15 - 280 - INTR.fx * 0.01 / 0.4, abs=1) and ys.min() == 200 + 10 - 190
    assert tracking.mask_box(mask, (300, 200)) == (315.0, 210.0, 10.0, 10.0)
    assert tracking.warp_box(np.eye(3), (1.0, 2.0, 3.0, 4.0)) == pytest.approx((1.0, 2.0, 3.0, 4.0))


def test_detector_scale_keeps_the_frames_scale_and_restores_the_network():
    class Transform:
        min_size, max_size = (640,), 1333

    class RPN:
        _pre_nms_top_n = {"training": 1200, "testing": 600}
        _post_nms_top_n = {"training": 600, "testing": 300}

    class Net:
        transform, rpn = Transform(), RPN()

    class Model:
        net = Net()

    class TwoStage:
        fruit_model = Model()

    m = TwoStage()
    tr = m.fruit_model.net.transform
    with tracking.detector_scale(m, (160, 160), (480, 640)):
        assert tr.min_size[-1] == pytest.approx(160 * 640 / 480)  # the frame's 480 -> 640 scale
        assert m.fruit_model.net.rpn._post_nms_top_n["testing"] == 50
    assert tr.min_size == (640,) and tr.max_size == 1333 and m.fruit_model.net.rpn._pre_nms_top_n["testing"] == 600
    with tracking.detector_scale(object(), (160, 160), (480, 640)):  # no torchvision detector inside: nothing
        pass


def test_models_are_loaded_once_per_process(monkeypatch):
    calls = []
    import tomatovision.models as models

    monkeypatch.setattr(models, "get", lambda name: calls.append(name) or object())
    a, b = tracking.cached_model("x"), tracking.cached_model("x")
    assert a is b and calls == ["x"]


class _Truth:
    """A model that returns the camera's true target mask (and a decoy) and counts its runs."""

    def __init__(self):
        self.cam, self.runs, self.shapes = None, 0, []
        self.score_threshold = 0.5

    def predict(self, frame):
        self.runs += 1
        self.shapes.append(frame.depth.shape)
        inst = Instances(image_size=frame.depth.shape)
        decoy = np.zeros(frame.depth.shape, bool)
        decoy[:8, :8] = True
        inst.append(Instance.from_mask("fruit", decoy, score=0.9))
        inst.append(Instance.from_mask("fruit", self.cam.last_gt_mask, score=0.95))
        inst.append(Instance.from_mask("fruit", self.cam.last_gt_mask, score=0.1))  # below the threshold
        return inst


def test_model_runs_every_kth_frame_on_a_window_and_the_mask_is_carried(monkeypatch):
    sc = growth_angle_scenario(0, 1, 45.0)
    noise = DepthNoiseModel.for_camera("d435")
    truth = _Truth()
    monkeypatch.setattr(tracking, "cached_model", lambda name: truth)
    monkeypatch.setattr("tomatovision.control.sim.cached_model", lambda name: truth)
    cam = CameraSim(sc.world, INTR, noise, mode="render", model="truth", seed=1, detect_every=3)
    truth.cam = cam
    ref = CameraSim(sc.world, INTR, noise, mode="render", seed=1)
    T = sc.T_start
    for k in range(7):
        T = T @ transl([0.002, -0.001, 0.004])
        m, r = cam.observe(T), ref.observe(T)
        assert m.ok and r.ok, (m.reason, r.reason)
        assert abs(m.u - r.u) < 1.5 and abs(m.v - r.v) < 1.5  # carried masks stay on the target
        assert np.linalg.norm(m.center - r.center) < 0.004
    assert truth.runs == 3 and cam.stats["model_runs"] == 3  # frames 0, 3, 6
    assert truth.shapes[0] == (480, 640) and max(truth.shapes[1:]) < (480, 640)  # then windows
    assert cam.stats["frames"] == 7 and cam.stats["full_frames"] == 1
    assert ref.stats["full_frames"] == 0 and ref.last_frame.depth.shape < (480, 640)


def test_ground_truth_window_measures_like_the_full_frame():
    sc = growth_angle_scenario(0, 2, 60.0)
    noise = DepthNoiseModel.for_camera("ideal")
    a = CameraSim(sc.world, INTR, noise, mode="render", seed=1).observe(sc.T_start)
    b = CameraSim(sc.world, INTR, noise, mode="render", seed=1, roi=False).observe(sc.T_start)
    assert a.ok and b.ok
    assert [a.u, a.v, a.phi_deg, a.zc] == pytest.approx([b.u, b.v, b.phi_deg, b.zc], abs=1e-6)
    assert a.p1 == pytest.approx(b.p1) and np.allclose(a.center, b.center, atol=1e-6)
    assert a.truncated == b.truncated
