"""Refuse rather than invent: the position methods say why they cannot answer (estimators/plausibility.py)."""
from __future__ import annotations

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.estimators import estimate_position
from tomatovision.estimators.noise_floor import ray_ellipsoid
from tomatovision.estimators.plausibility import (TOMATO_RADIUS_M, camera_range, coverage_reason, inscribed_ellipse,
                                                  radius_reason, range_reason)
from tomatovision.estimators.position import METHODS
from tomatovision.frame import RGBDFrame
from tomatovision.instances import mask_bbox

D435 = CameraIntrinsics.from_model("d435")


def sphere_frame(center, r=0.02, background=0.9, intr=D435, fruit_depth=True):
    """A sphere before a flat background; with fruit_depth=False its pixels have no depth (inside min range)."""
    hits = ray_ellipsoid(center, (r, r, r), (0, 1, 0), intr)
    z = np.where(hits.mask, hits.depth if fruit_depth else 0.0, background)
    return RGBDFrame(np.zeros((intr.height, intr.width, 3), np.uint8), z.astype(np.float32), intr), hits.mask


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("region", ["mask", "box"])
def test_fruit_inside_the_minimum_range_is_refused(method, region):
    # a fruit at 0.22 m before a D435 (min range 0.28 m): the fruit has no depth, the background around it has
    frame, mask = sphere_frame((0.0, 0.0, 0.22), fruit_depth=False)
    res = estimate_position(frame, mask=mask, method=method, region=region)
    assert not res.ok and res.center is None
    assert ("depth" in res.reason) or ("cluster" in res.reason)


def test_box_cluster_that_is_not_the_masks_surface_is_refused():
    # the fruit's own depth covers a fifth of it (stereo holes); the box's largest cluster is the background
    frame, mask = sphere_frame((0.0, 0.0, 0.6), r=0.015, background=1.0)
    z = frame.depth.copy()
    v, u = np.nonzero(mask)
    holes = np.random.default_rng(0).random(len(v)) > 0.2
    z[v[holes], u[holes]] = 0.0
    frame = RGBDFrame(frame.rgb, z, D435)
    box = estimate_position(frame, mask=mask, method="cap-mean", region="box")
    assert not box.ok and "cluster" in box.reason
    assert not estimate_position(frame, mask=mask, method="cap-mean", region="mask").ok  # < 25 % with depth


def test_a_real_fruit_is_answered_and_near_the_truth():
    frame, mask = sphere_frame((0.02, -0.01, 0.5), r=0.02)
    for region in ("mask", "box"):
        res = estimate_position(frame, mask=mask, method="cap-mean", region=region)
        assert res.ok, res.reason
        assert np.linalg.norm(np.subtract(res.center, (0.02, -0.01, 0.5))) < 0.003


def test_apparent_radius_outside_tomato_sizes_is_refused():
    # a "fruit" of radius 0.15 m (a leaf blob, a wall): the box at its depth gives an implausible radius
    frame, mask = sphere_frame((0.0, 0.0, 0.8), r=0.15, background=2.0)
    res = estimate_position(frame, mask=mask, method="bbox-mean")
    assert not res.ok and "outside tomato sizes" in res.reason


def test_sphere_fit_far_from_the_apparent_size_is_refused():
    # a flat patch the size of a fruit: a sphere fit runs off to a huge radius
    frame, mask = sphere_frame((0.0, 0.0, 0.5), r=0.02)
    z = np.where(mask, 0.5, frame.depth).astype(np.float32)
    z = z + np.random.default_rng(1).normal(0, 2e-4, z.shape).astype(np.float32)
    res = estimate_position(RGBDFrame(frame.rgb, z, D435), mask=mask, method="sphere-lsq")
    assert not res.ok and ("radius" in res.reason or "front" in res.reason)


def test_rules():
    assert camera_range(D435) == (0.28, 3.0) and camera_range(CameraIntrinsics(400, 400, 320, 240, 640, 480)) is None
    assert range_reason(0.2, D435) and not range_reason(0.5, D435)
    assert not range_reason(0.2, CameraIntrinsics(400, 400, 320, 240, 640, 480))  # unknown camera: no rule
    assert radius_reason(0.12) and not radius_reason(0.03)
    assert TOMATO_RADIUS_M[0] < 0.010 < 0.048 < TOMATO_RADIUS_M[1]  # cherry and large beefsteak both inside
    assert coverage_reason(24, 100) and not coverage_reason(25, 100) and coverage_reason(0, 0) == "empty region"
    e = inscribed_ellipse((10, 20, 40, 20), (60, 80), scale=1.0)
    assert e[30, 30] and not e[20, 10] and abs(e.sum() - np.pi * 20 * 10) < 0.05 * np.pi * 200
    assert mask_bbox(e)[2] <= 40
