"""Crops with shifted intrinsics give the estimators' full-frame results exactly (only the cost changes)."""
import numpy as np
import pytest

from tomatovision.data import load
from tomatovision.estimators.approach import classify_approach
from tomatovision.estimators.noise_floor import noise_floor
from tomatovision.estimators.pose import estimate_pose
from tomatovision.estimators.position import estimate_position
from tomatovision.evaluation.crop import crop_window, fruit_crop
from tomatovision.matching import gt_masks
from tomatovision.depth_noise import DepthNoiseModel

from . import small_dataset


@pytest.fixture(scope="module")
def fruits(tmp_path_factory):
    ds = load(small_dataset(tmp_path_factory, frames=2))
    out = []
    for s in ds:
        fms = gt_masks(s.instances)
        for lab in s.fruits:
            if lab.visible_fraction >= 0.5:
                out.append((s, lab, fms.fruit(lab.fruit_id), fms.peduncle()))
    assert len(out) >= 5
    return out


def test_window_keeps_a_margin_and_clips_at_the_border():
    assert crop_window((10.0, 20.0, 5.0, 6.0), (100, 200), 3) == (7, 17, 18, 29)
    assert crop_window((0.0, 0.0, 5.0, 6.0), (100, 200), 3) == (0, 0, 8, 9)
    assert crop_window((190.0, 95.0, 10.0, 5.0), (100, 200), 3) == (187, 92, 200, 100)


def test_approach_pose_position_and_noise_floor_are_unchanged_by_the_crop(fruits):
    noise = DepthNoiseModel.for_camera("d405")
    for s, lab, fm, ped in fruits:
        fr = s.frame
        c = fruit_crop(fr, fm.bbox)
        for method in ("ellipse", "ellipse-depth"):
            a = classify_approach(fm.mask, ped, depth=fr.depth, intrinsics=fr.intrinsics, method=method)
            b = classify_approach(c.cut(fm.mask), c.cut(ped), depth=c.depth, intrinsics=c.intrinsics, method=method)
            assert (a.label, a.rule, a.n_in, a.n_left, a.n_right, a.truncated) == \
                   (b.label, b.rule, b.n_in, b.n_left, b.n_right, b.truncated)
            assert b.e_base[0][0] + c.x0 == pytest.approx(a.e_base[0][0], abs=1e-3)
        p, q = estimate_pose(fm.mask, fr.depth, fr.intrinsics), estimate_pose(c.cut(fm.mask), c.depth, c.intrinsics)
        assert (p.ok, p.truncated) == (q.ok, q.truncated)
        assert (q.phi_deg, q.theta_deg) == pytest.approx((p.phi_deg, p.theta_deg), abs=1e-9)
        assert c.to_full(q.p1) == pytest.approx(p.p1, abs=1e-9)
        for method in ("bbox-mean", "sphere-ransac"):
            for region in ("mask", "box"):
                u = estimate_position(fr, mask=fm.mask, bbox=fm.bbox, method=method, region=region)
                v = estimate_position(c.frame, mask=c.cut(fm.mask), bbox=c.box(fm.bbox), method=method, region=region)
                assert (u.ok, u.n_points, u.truncated) == (v.ok, v.n_points, v.truncated)
                if u.ok:
                    assert np.allclose(u.center, v.center, atol=1e-9)
        f = noise_floor(lab, fr.intrinsics, noise, mask=fm.mask & (fr.depth > 0))
        g = noise_floor(lab, c.intrinsics, noise, mask=c.cut(fm.mask) & (c.depth > 0))
        assert f.n_pixels == g.n_pixels and g.median_mm == pytest.approx(f.median_mm, rel=1e-6)


def test_sweep_3d_is_unchanged_by_the_crop(fruits):
    from tomatovision.evaluation.approach import SWEEP_OBSTACLES, _sweep_api
    from tomatovision.matching import gt_masks as masks_of

    classify, stem_points = _sweep_api()
    for s, lab, fm, _ in fruits:
        fr = s.frame
        pts = stem_points(masks_of(s.instances).class_mask(SWEEP_OBSTACLES), fr.depth, fr.intrinsics)
        c = fruit_crop(fr, fm.bbox)
        a = classify(fm.mask, None, fr.depth, fr.intrinsics, points=pts)
        b = classify(c.cut(fm.mask), None, c.depth, c.intrinsics, points=pts)
        assert (a.label, a.ok, a.truncated) == (b.label, b.ok, b.truncated)
        assert a.extra["gaps_m"] == b.extra["gaps_m"]
