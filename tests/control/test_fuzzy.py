"""Fuzzy gain scheduling (Table 1): our vectorised Mamdani against scikit-fuzzy's control API."""
from __future__ import annotations

import numpy as np
import pytest

from tomatovision.control.fuzzy import IN_PEAKS, RULES, FuzzyGains, Mamdani, skfuzzy_reference, tri_memberships

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning:skfuzzy")


def test_matches_skfuzzy_on_a_grid():
    ours = Mamdani(n_grid=201)
    ref = skfuzzy_reference(n_grid=201)
    g = np.linspace(-1.0, 1.0, 9)
    E, D = np.meshgrid(g, g)
    y = ours.infer(E, D)
    y_ref = np.array([[ref(e, d) for e in g] for d in g])
    assert np.abs(y - y_ref).max() < 5e-3  # discrete vs piecewise-linear centroid
    off = np.random.default_rng(0).uniform(-1, 1, (2, 12))
    assert np.abs(ours.infer(*off) - np.array([ref(e, d) for e, d in off.T])).max() < 5e-3


def test_table_shape_and_values():
    assert len(RULES) == 7 and all(len(r) == 7 for r in RULES)
    m = Mamdani()
    # centre of the table (ZE, ZE) is ST -> smallest gain; corners are B -> largest
    assert m.infer(0.0, 0.0) < 0.15
    assert m.infer(1.0, 1.0) > 0.85 and m.infer(-1.0, 0.0) > 0.85
    # the table is symmetric in e and in de
    g = np.linspace(-1, 1, 13)
    E, D = np.meshgrid(g, g)
    assert m.infer(E, D) == pytest.approx(m.infer(-E, D), abs=1e-12)
    assert m.infer(E, D) == pytest.approx(m.infer(E, -D), abs=1e-12)
    # inputs beyond the universe are clipped
    assert m.infer(5.0, 0.0) == pytest.approx(m.infer(1.0, 0.0))


def test_memberships_form_a_partition():
    x = np.linspace(-1, 1, 101)
    mu = tri_memberships(x, IN_PEAKS)
    assert mu.sum(1) == pytest.approx(np.ones(101))
    assert mu.shape == (101, 7)


def test_gains_stay_in_their_ranges():
    fg = FuzzyGains(e_scale=np.ones(5), de_scale=np.ones(5), kp_range=np.c_[np.full(5, 1.0), np.full(5, 3.0)],
                    kd_range=np.c_[np.zeros(5), np.full(5, 0.5)])
    rng = np.random.default_rng(1)
    for _ in range(20):
        kp, kd = fg.gains(rng.uniform(-2, 2, 5), rng.uniform(-2, 2, 5))
        assert np.all((kp >= 1.0) & (kp <= 3.0)) and np.all((kd >= 0.0) & (kd <= 0.5))
    kp0, _ = fg.gains(np.zeros(5), np.zeros(5))
    kp1, _ = fg.gains(np.ones(5), np.zeros(5))
    assert np.all(kp1 > kp0 + 1.0)  # large errors schedule large gains
