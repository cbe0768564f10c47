"""Ellipse approach-direction rule (approach-direction-ellipse-yolov8.txt sec. 2.2) on hand-built masks."""
from __future__ import annotations

import numpy as np
import pytest

from tomatovision.camera import CameraIntrinsics
from tomatovision.estimators import classify_approach
from tomatovision.estimators.approach import ellipse_radius2, fit_ellipse
from tomatovision.estimators.noise_floor import ray_ellipsoid

H, W = 240, 320
INTR = CameraIntrinsics(433.0, 433.0, 159.5, 119.5, W, H, 1e-4, "test")


def ellipse_mask(e, shape=(H, W)) -> np.ndarray:
    v, u = np.mgrid[: shape[0], : shape[1]]
    return ellipse_radius2(e, u.astype(float), v.astype(float)) <= 1.0


def canonical(e):
    """((cx, cy), (major, minor), angle of the major axis in [0, 180))."""
    (cx, cy), (w, h), a = e
    if w < h:
        w, h, a = h, w, a + 90.0
    return cx, cy, w, h, a % 180.0


FRUIT_E = ((160.3, 121.7), (90.0, 64.0), 35.0)  # major axis 90 px at 35 deg, minor 64 px


@pytest.fixture
def fruit():
    return ellipse_mask(FRUIT_E)


@pytest.mark.parametrize("fit", ["fitEllipse", "ams", "direct"])
def test_e_base_matches_known_ellipse(fruit, fit):
    e, why = fit_ellipse(fruit, fit)
    assert e is not None, why
    cx, cy, major, minor, ang = canonical(e)
    assert cx == pytest.approx(160.3, abs=0.3) and cy == pytest.approx(121.7, abs=0.3)
    # the contour runs through boundary pixel centres, about half a pixel inside the true edge
    assert major == pytest.approx(89.0, abs=1.2) and minor == pytest.approx(63.0, abs=1.2)
    assert ang == pytest.approx(35.0, abs=0.5)


def test_e_in_e_out_are_scaled_e_base(fruit):
    r = classify_approach(fruit, np.zeros_like(fruit), shrink=0.15, grow=0.15)
    (c0, (w0, h0), a0), (c1, (w1, h1), a1), (c2, (w2, h2), a2) = r.e_base, r.e_in, r.e_out
    assert c0 == c1 == c2 and a0 == a1 == a2
    assert (w1 / w0, h1 / h0) == pytest.approx((0.85, 0.85)) and (w2 / w0, h2 / h0) == pytest.approx((1.15, 1.15))


def _strip(u0, u1, v0=40, v1=125):
    """A vertical peduncle strip, by default hanging from above the fruit to its middle (mask stays whole)."""
    m = np.zeros((H, W), bool)
    m[v0:v1, u0:u1] = True
    return m


def test_strip_on_left_half_gives_right(fruit):
    ped = _strip(135, 141)  # over the fruit left of its centre (cx = 160.3)
    r = classify_approach(fruit & ~ped, ped)
    assert r.ok and r.label == "right" and r.rule == "one-side"
    assert r.n_in > 50 and r.n_left > r.n_in and r.n_right == 0
    mped = ped[:, ::-1]  # the mirror image: strip on the right half
    m = classify_approach(fruit[:, ::-1] & ~mped, mped)
    assert m.label == "left" and m.n_left == 0 and m.n_right == r.n_left


def test_peduncle_outside_e_out_is_front(fruit):
    ped = _strip(60, 250, 5, 12)  # a horizontal strip far above the fruit
    r = classify_approach(fruit, ped)
    assert r.ok and r.label == "front" and r.rule == "front-clear"
    assert (r.n_in, r.n_left, r.n_right) == (0, 0, 0)


def test_peduncle_in_ring_between_e_in_and_e_out_is_front(fruit):
    v, u = np.mgrid[:H, :W]
    r2 = ellipse_radius2(FRUIT_E, u.astype(float), v.astype(float))
    ring = (r2 > 1.0) & (r2 <= 1.1 ** 2) & (u < 140)  # outside the fruit, inside E_out, on the left
    r = classify_approach(fruit, ring)
    assert r.label == "front" and r.n_in == 0 and r.n_left > 20 and r.n_right == 0


def test_both_sides_approach_from_fewer_pixels(fruit):
    ped = _strip(140, 152) | _strip(170, 174)  # 12 px wide on the left, 4 px wide on the right
    r = classify_approach(fruit & ~ped, ped)
    assert r.rule == "fewer-pixels" and r.n_left > 2 * r.n_right > 0 and r.label == "right"


def test_in_threshold(fruit):
    ped = np.zeros((H, W), bool)
    ped[120:122, 150:152] = True  # 4 px at the fruit centre, left of cx
    assert classify_approach(fruit, ped).label == "right"
    r = classify_approach(fruit, ped, min_in_px=5)
    assert r.label == "front" and r.n_in == 4 and r.in_threshold == 5
    r = classify_approach(fruit, ped, min_in_frac=0.01)
    area_in = np.pi * r.e_in[1][0] * r.e_in[1][1] / 4  # ~ pi * 0.85^2 * 89 * 63 / 4 = 3180 px
    assert area_in == pytest.approx(3180, rel=0.01)
    assert r.in_threshold == int(np.ceil(0.01 * area_in)) == 32 and r.label == "front"


def test_neighbourhood_touching_ignores_detached_pieces(fruit):
    left = _strip(135, 139)  # over the fruit (touches it)
    v, u = np.mgrid[:H, :W]
    r2 = ellipse_radius2(FRUIT_E, u.astype(float), v.astype(float))
    blob = (r2 > 1.09 ** 2) & (r2 <= 1.13 ** 2) & (u > 170)  # detached arc (>= 2.9 px gap) inside E_out
    ped = left | blob
    cls = classify_approach(fruit & ~left, ped)
    tch = classify_approach(fruit & ~left, ped, neighbourhood="touching")
    assert cls.n_right > cls.n_left and cls.label == "left"
    assert tch.n_right == 0 and tch.n_left == cls.n_left and tch.label == "right"


@pytest.fixture
def sphere_scene():
    """A rendered 30 mm sphere at 0.35 m and a vertical peduncle strip over its left half."""
    hits = ray_ellipsoid((0.0, 0.0, 0.35), (0.03, 0.03, 0.03), (0, 1, 0), INTR)
    fruit = hits.mask
    ped = _strip(140, 146, 60, 120)
    return fruit, hits.depth.copy(), ped


def test_peduncle_behind_fruit_depth_variant_says_front(sphere_scene):
    fruit, depth, ped = sphere_scene
    depth[ped] = 0.35 + 0.01  # 1 cm behind the fruit centre: hidden in reality, a segmentation leak here
    plain = classify_approach(fruit, ped)
    deep = classify_approach(fruit, ped, depth=depth, intrinsics=INTR, method="ellipse-depth")
    assert plain.label == "right" and plain.n_in > 0
    assert deep.label == "front" and deep.n_in == 0 and deep.n_behind == deep.n_in_raw == plain.n_in
    assert deep.n_left == plain.n_left  # the side counts keep every pixel


def test_peduncle_in_front_depth_variant_agrees(sphere_scene):
    fruit, depth, ped = sphere_scene
    depth[ped] = depth[ped] - 0.003  # lying on the fruit surface
    deep = classify_approach(fruit & ~ped, ped, depth=depth, intrinsics=INTR, method="ellipse-depth")
    assert deep.label == "right" and deep.n_behind == 0 and deep.n_in == deep.n_in_raw > 0


def test_depth_variant_invalid_peduncle_depth(sphere_scene):
    fruit, depth, ped = sphere_scene
    d = depth.copy()
    d[ped] = 0.0  # no depth at all on the peduncle: kept (conservative), reported
    r = classify_approach(fruit, ped, depth=d, intrinsics=INTR, method="ellipse-depth")
    assert r.label == "right" and r.n_behind == 0 and r.extra["n_no_depth"] == r.n_in_raw
    d = depth.copy()
    d[ped] = 0.37
    d[ped & (np.arange(H)[:, None] > 100)] = 0.0  # half the strip lost: filled from its own component
    r = classify_approach(fruit, ped, depth=d, intrinsics=INTR, method="ellipse-depth")
    assert r.label == "front" and r.n_behind == r.n_in_raw and r.extra["n_no_depth"] == 0
    r = classify_approach(fruit, ped, depth=depth * 0, intrinsics=INTR, method="ellipse-depth")
    assert r.label == "right"  # no fruit depth: nothing can be judged behind


def test_depth_variant_without_intrinsics_uses_median_margin(sphere_scene):
    fruit, depth, ped = sphere_scene
    z_med = float(np.median(depth[fruit]))
    d = depth.copy()
    d[ped] = z_med + 0.004  # within the 5 mm margin of the median: not behind
    assert classify_approach(fruit, ped, depth=d, method="ellipse-depth").label == "right"
    d[ped] = z_med + 0.006
    assert classify_approach(fruit, ped, depth=d, method="ellipse-depth").label == "front"


def test_split_fruit_mask_needs_hull_outline(fruit):
    ped = _strip(135, 141, 20, 220)  # crosses the whole fruit: the visible fruit mask falls in two pieces
    largest = classify_approach(fruit & ~ped, ped)
    hull = classify_approach(fruit & ~ped, ped, outline="hull")
    assert largest.e_base[0][0] > 165  # fitted to the right piece only
    cx, cy, major, minor, ang = canonical(hull.e_base)
    assert (cx, cy) == pytest.approx((160.3, 121.7), abs=1.0) and ang == pytest.approx(35.0, abs=2.0)
    assert hull.label == "right" and hull.n_right == 0


def test_fits_agree_on_label(fruit):
    ped = _strip(175, 181)
    labels = {f: classify_approach(fruit & ~ped, ped, fit=f).label for f in ("fitEllipse", "ams", "direct")}
    assert set(labels.values()) == {"left"}


def test_degenerate_inputs():
    empty = np.zeros((H, W), bool)
    r = classify_approach(empty, empty)
    assert not r.ok and r.label == "unknown" and "empty" in r.reason
    tiny = empty.copy()
    tiny[10:12, 10:12] = True  # contour of 4 points
    r = classify_approach(tiny, empty)
    assert not r.ok and r.label == "unknown" and "< 5" in r.reason
    line = empty.copy()
    line[50, 20:120] = True  # 1-px line: degenerate ellipse
    r = classify_approach(line, empty)
    assert not r.ok and r.label == "unknown"
    r = classify_approach(np.ones((5, 5), bool), empty)
    assert not r.ok and "shape" in r.reason
    r = classify_approach(ellipse_mask(FRUIT_E), empty, method="ellipse-depth")
    assert not r.ok and "depth" in r.reason


def test_fruit_cut_by_border_gives_valid_result():
    e = ((12.0, 120.0), (70.0, 60.0), 0.0)  # centre 12 px from the left edge
    fruit = ellipse_mask(e)
    ped = np.zeros((H, W), bool)
    ped[60:120, 30:34] = True  # from above to the middle, right of the mask centre
    r = classify_approach(fruit & ~ped, ped)
    assert r.ok and r.truncated and r.label in ("left", "right")
    assert all(np.isfinite(x) for x in (*r.e_base[0], *r.e_base[1], r.e_base[2]))


def test_draw_marks_ellipses_without_touching_input(fruit):
    r = classify_approach(fruit, _strip(135, 141))
    img = np.zeros((H, W, 3), np.uint8)
    out = r.draw(img)
    assert img.sum() == 0 and out.shape == img.shape
    assert (out[..., 2] > 0).sum() > 100  # E_base / E_out outlines drawn
    assert classify_approach(np.zeros((H, W), bool), np.zeros((H, W), bool)).draw(img).sum() == 0
