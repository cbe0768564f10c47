"""conjugate pose with the peduncle's attachment (rendered fruit + peduncle of known pose), and refusals."""
import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.conventions import axial_diff_deg, axis_from_phi_theta
from tomatovision.estimators.pose import estimate_pose
from tomatovision.estimators.pose_peduncle import attachment_point
from tomatovision.synth import meshes
from tomatovision.depth_noise import DepthNoiseModel
from tomatovision.synth.render import render
from tomatovision.synth.scene import Fruit, Scene, Tube

INTR = CameraIntrinsics.from_model("d405")


def scene(phi, theta, semi_axes, center=(0.0, 0.0, 0.35), camera="ideal", seed=0, peduncle=True):
    """A fruit of known axis with a peduncle leaving its calyx upward and toward the camera."""
    axis = axis_from_phi_theta(phi, theta)  # calyx to blossom, points down the image
    t = np.cross(axis, [0.3, 0.1, 1.0])
    t /= np.linalg.norm(t)
    rot = np.stack([axis, t, np.cross(axis, t)], -1)
    c = np.asarray(center, float)
    f = Fruit(0, c, rot, semi_axes, "cherry", "red", np.array([0.7, 0.1, 0.1]), -axis)
    tubes = []
    if peduncle:
        k = f.calyx_point
        up = np.array([0.0, -1.0, 0.0])
        d = -axis + 0.6 * up + np.array([0.0, 0.0, -0.4])
        d /= np.linalg.norm(d)
        tubes.append(Tube("peduncle", meshes.bezier(k, k + 0.015 * d, k + 0.03 * d + 0.01 * up, 20), 0.0025,
                          np.array([0.3, 0.5, 0.2]), 0))
    sc = Scene(fruits=[f], tubes=tubes, background_z=0.9,
               light=dict(direction=np.array([0.1, 0.2, -1.0]), ambient=0.5, diffuse=0.5, specular=0.0,
                          shininess=20.0, camera_light=0.2))
    r = render(sc, INTR, DepthNoiseModel.for_camera(camera), np.random.default_rng(seed))
    fruit = r.object_ids == r.objects.index(("fruit", 0))
    ped = (r.object_ids == r.objects.index(("peduncle", 0))) if peduncle else np.zeros_like(fruit)
    return fruit, ped, r.depth


def test_attachment_point_is_the_peduncle_end_nearest_the_fruit():
    fruit = np.zeros((60, 60), bool)
    yy, xx = np.mgrid[:60, :60]
    fruit[(xx - 30) ** 2 + (yy - 35) ** 2 <= 15 ** 2] = True
    ped = np.zeros_like(fruit)
    ped[2:17, 29:32] = True  # ends 3 px above the fruit's top (row 20)
    other = np.zeros_like(fruit)
    other[40:42, 50:59] = True  # another peduncle, 5 px right of the fruit but not its nearest
    att = attachment_point(fruit, ped | other)
    assert att is not None and att["gap_px"] == pytest.approx(4.0, abs=0.6)
    u, v = att["uv"]
    assert abs(u - 30) < 1.0 and 14 <= v <= 18
    ped_far = np.zeros_like(fruit)
    ped_far[0:5, 29:32] = True  # 15 px away: not an attachment
    assert attachment_point(fruit, ped_far) is None
    assert attachment_point(fruit, None) is None


def test_peduncle_fixes_the_oblate_flip():
    # an untilted oblate fruit lying sideways (axis 70 deg from the vertical): the silhouette's long side is
    # transverse, near vertical, the depth gradient is ~0, and the hanging prior picks the wrong hypothesis
    fruit, ped, depth = scene(70, 0, (0.016, 0.024, 0.024))
    without = estimate_pose(fruit, depth, INTR, theta_mode="conjugate")
    assert without.ok and axial_diff_deg(without.phi_deg, 70) > 45  # the flip this feature is for
    r = estimate_pose(fruit, depth, INTR, theta_mode="conjugate", peduncle_mask=ped)
    assert r.ok and r.spheroid["decided_by"] == "peduncle" and r.spheroid["hypothesis"] == "oblate"
    assert axial_diff_deg(r.phi_deg, 70) < 3.0 and abs(r.theta_deg) < 4.0


@pytest.mark.parametrize("phi, theta", [(0, 0), (30, 25), (-40, -30), (15, 45), (60, 10)])
@pytest.mark.parametrize("shape", [(0.020, 0.014, 0.014), (0.016, 0.024, 0.024)], ids=["prolate", "oblate"])
def test_known_pose_with_peduncle(phi, theta, shape):
    fruit, ped, depth = scene(phi, theta, shape, camera="d405")
    r = estimate_pose(fruit, depth, INTR, theta_mode="conjugate", peduncle_mask=ped)
    assert r.ok
    assert r.spheroid["hypothesis"] == ("prolate" if shape[0] > shape[1] else "oblate")
    assert axial_diff_deg(r.phi_deg, phi) < 3.0
    # 8 deg: this scene's peduncle bends toward the camera at once, so its attachment reads a few degrees low
    # for the oblate fruit tilted 45 deg (the 3-D attachment prior pulls toward it)
    assert abs(r.theta_deg - theta) < 8.0


def test_near_round_silhouette_phi_from_the_attachment():
    # a prolate fruit tilted 55 deg toward the camera: its silhouette is nearly round
    errs = []
    for seed in range(3):
        fruit, ped, depth = scene(25, -55, (0.018, 0.015, 0.015), camera="d405", seed=seed)
        r = estimate_pose(fruit, depth, INTR, theta_mode="conjugate", peduncle_mask=ped)
        assert r.ok
        errs.append(axial_diff_deg(r.phi_deg, 25))
    assert np.mean(errs) < 8.0


def test_refuses_without_depth_or_outside_the_camera_range():
    fruit, ped, depth = scene(10, 20, (0.020, 0.014, 0.014))
    for mode in ("conjugate", "metric", "spheroid"):
        r = estimate_pose(fruit, np.zeros_like(depth), INTR, theta_mode=mode, peduncle_mask=ped)
        assert not r.ok and "too little valid depth" in r.reason and r.phi_deg == 0.0 and r.theta_deg == 0.0
    sparse = np.where(np.random.default_rng(0).random(depth.shape) < 0.3, depth, 0.0)  # 30 % of pixels
    r = estimate_pose(fruit, sparse, INTR, theta_mode="conjugate")
    assert not r.ok and "too little valid depth" in r.reason
    # the same fruit seen by a D435 (min_z 0.28 m) at 0.2 m: readings there are not measurements
    d435 = CameraIntrinsics.from_model("d435")
    near = np.where(depth > 0, depth - 0.15, 0.0)
    r = estimate_pose(fruit, near, d435, theta_mode="conjugate")
    assert not r.ok and "outside the d435 range" in r.reason
    # a camera without a known model has no range to enforce
    pinhole = CameraIntrinsics(INTR.fx, INTR.fy, INTR.cx, INTR.cy, INTR.width, INTR.height)
    assert estimate_pose(fruit, near, pinhole, theta_mode="conjugate").ok


@pytest.mark.parametrize("phi, theta", [(-5, 45), (10, 50)])
def test_tilted_prolate_with_near_round_silhouette_from_the_3d_attachment(phi, theta):
    # a prolate fruit (16 x 13 mm) tilted 45-50 deg: the silhouette is nearly round (anisotropy < 0.1), the
    # silhouette / slope / relief fit alone overestimates the tilt; the line from the fruit's centre to the
    # peduncle's 3-D attachment (with depth) is the axis
    errs, without = [], []
    for seed in range(3):
        fruit, ped, depth = scene(phi, theta, (0.016, 0.013, 0.013), center=(0.03, -0.02, 0.35), camera="d405",
                                  seed=seed)
        r = estimate_pose(fruit, depth, INTR, theta_mode="conjugate", peduncle_mask=ped)
        assert r.ok and r.spheroid["anisotropy"] < 0.1 and r.spheroid["attachment_prior"]["used"]
        assert r.spheroid["attachment"]["xyz"] is not None
        errs.append((axial_diff_deg(r.phi_deg, phi), abs(r.theta_deg - theta)))
        r0 = estimate_pose(fruit, depth, INTR, theta_mode="conjugate", peduncle_mask=ped,
                           conjugate_kwargs={"grid_kw": {"att_sd_deg": 0}})
        without.append(abs(r0.theta_deg - theta))
    phi_e, theta_e = np.mean(errs, axis=0)
    assert phi_e < 3.0 and theta_e < 6.0
    assert np.mean(without) > theta_e + 3.0  # what the prior is for


def test_attachment_3d_is_near_the_calyx():
    fruit, ped, depth = scene(10, 30, (0.020, 0.014, 0.014), camera="ideal")
    att = attachment_point(fruit, ped, depth=depth, intrinsics=INTR)
    axis = axis_from_phi_theta(10, 30)
    calyx = np.array([0.0, 0.0, 0.35]) - 0.020 * axis
    assert att["xyz"] is not None and np.linalg.norm(np.array(att["xyz"]) - calyx) < 0.006
    assert attachment_point(fruit, ped)["xyz"] is None  # no depth: image point only


def test_association_rejects_passing_and_neighbouring_peduncles():
    yy, xx = np.mgrid[:80, :80]
    fruit = (xx - 40) ** 2 + (yy - 45) ** 2 <= 15 ** 2
    own = np.zeros_like(fruit)
    own[10:27, 39:42] = True  # ends 3 px above the fruit's top (row 30): the calyx sits between
    passing = np.zeros_like(fruit)
    passing[20:75, 56:59] = True  # runs down the fruit's right side, touching it: no end at the fruit
    att = attachment_point(fruit, own | passing)
    assert att is not None and abs(att["uv"][0] - 40) < 1.5 and att["uv"][1] < 30 and att["n_rejected"] == 1
    assert attachment_point(fruit, passing) is None
    # a neighbour's peduncle ending between the two fruits but nearer the neighbour is not this fruit's
    other = (xx - 40) ** 2 + (yy - 5) ** 2 <= 12 ** 2  # a fruit above, 28 px away
    stub = np.zeros_like(fruit)
    stub[19:24, 30:33] = True  # within reach of this fruit (about 8 px) but nearer the other one (about 6 px)
    assert attachment_point(fruit, stub) is not None  # without the other fruit it would be taken
    assert attachment_point(fruit, stub, other_fruits=other) is None
