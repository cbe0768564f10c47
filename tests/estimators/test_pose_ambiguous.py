"""conjugate pose refuses ("ambiguous") where its cues cannot tell prolate from oblate, and not where they can."""
import numpy as np
import pytest

from tomatovision.conventions import axial_diff_deg
from tomatovision.estimators.pose import estimate_pose
from tomatovision.estimators.pose_conjugate import AMBIGUOUS_CONFLICT, AMBIGUOUS_NO_CUE, AMBIGUOUS_WEAK

from .test_pose_conjugate import INTR, rendered

PROLATE = (0.020, 0.014, 0.014)
OBLATE = (0.016, 0.024, 0.024)


def bar(mask, where: str, length: int = 26, gap: int = 4) -> np.ndarray:
    """A 3-px peduncle-like bar leaving the silhouette's top or right side, ``gap`` px off the mask."""
    v, u = np.nonzero(mask)
    cu, cv = int(round(u.mean())), int(round(v.mean()))
    out = np.zeros_like(mask)
    if where == "top":
        out[v.min() - gap - length:v.min() - gap, cu - 1:cu + 2] = True
    else:
        out[cv - 1:cv + 2, u.max() + gap:u.max() + gap + length] = True
    return out


def blob(mask, phi_deg: float, frac: float = 0.8, r: int = 3) -> np.ndarray:
    """A small calyx disc on the silhouette along image direction phi (from v toward +u), ``frac`` of the way out."""
    v, u = np.nonzero(mask)
    cu, cv = u.mean(), v.mean()
    d = -np.array([np.sin(np.radians(phi_deg)), np.cos(np.radians(phi_deg))])  # up the image along the axis
    ext = np.max((u - cu) * d[0] + (v - cv) * d[1])
    pu, pv = cu + frac * ext * d[0], cv + frac * ext * d[1]
    yy, xx = np.mgrid[:mask.shape[0], :mask.shape[1]]
    return (xx - pu) ** 2 + (yy - pv) ** 2 <= r * r


@pytest.fixture(scope="module")
def tilted():
    return rendered(0, 40, PROLATE)  # prolate, axis vertical in the image, tilted 40 deg: a clear gradient


def test_conflicting_cues_are_refused_with_the_reason(tilted):
    mask, depth = tilted
    # the peduncle meets the fruit at its side, i.e. on the short axis (says oblate); the gradient says prolate
    r = estimate_pose(mask, depth, INTR, theta_mode="conjugate", peduncle_mask=bar(mask, "right"))
    assert not r.ok and r.reason == AMBIGUOUS_CONFLICT
    assert r.phi_deg == 0.0 and r.theta_deg == 0.0 and r.axis is None  # no made-up angle
    assert r.spheroid["gradient_clear"] and r.spheroid["decided_by"] == "peduncle"
    assert axial_diff_deg(r.spheroid["guess_phi_deg"], 0.0) > 80  # what it would have guessed: a flip
    # the old rule (the attachment wins) answers, and flips
    g = estimate_pose(mask, depth, INTR, theta_mode="conjugate", peduncle_mask=bar(mask, "right"),
                      conjugate_kwargs={"on_conflict": "peduncle"})
    assert g.ok and axial_diff_deg(g.phi_deg, 0.0) > 80


def test_agreeing_cues_are_not_refused(tilted):
    mask, depth = tilted
    for ped in (bar(mask, "top"), None):  # attachment on the long axis, or the gradient alone
        r = estimate_pose(mask, depth, INTR, theta_mode="conjugate", peduncle_mask=ped)
        assert r.ok and r.reason == ""
        assert r.spheroid["hypothesis"] == "prolate" and r.spheroid["ambiguous"] == ""
        assert axial_diff_deg(r.phi_deg, 0.0) < 2.0 and abs(r.theta_deg - 40) < 5.0


def test_a_weak_gradient_does_not_decide():
    mask, depth = rendered(0, 4, PROLATE)  # 4 deg of tilt: a slope a transverse asymmetry can also make
    r = estimate_pose(mask, depth, INTR, theta_mode="conjugate")
    assert r.spheroid["gradient_norm"] < 0.12 and not r.spheroid["gradient_clear"]
    assert r.ok and r.spheroid["decided_by"] == "prior"
    strict = estimate_pose(mask, depth, INTR, theta_mode="conjugate", conjugate_kwargs={"refuse_prior_aniso": 0.1})
    assert not strict.ok and strict.reason == AMBIGUOUS_NO_CUE


def test_the_calyx_stands_in_for_a_missing_peduncle():
    # an oblate fruit whose axis leans 60 deg in the image, hardly tilted: the hanging prior picks the other
    # (nearer-vertical) axis and the weak gradient disagrees: refused; its calyx, on the axis' upper end, decides
    mask, depth = rendered(60, 3, OBLATE)
    alone = estimate_pose(mask, depth, INTR, theta_mode="conjugate")
    assert not alone.ok and alone.reason == AMBIGUOUS_WEAK and alone.spheroid["decided_by"] == "prior"
    assert axial_diff_deg(alone.spheroid["guess_phi_deg"], 60) > 60
    r = estimate_pose(mask, depth, INTR, theta_mode="conjugate", calyx_mask=blob(mask, 60) & mask)
    assert r.ok and r.spheroid["decided_by"] == "calyx" and r.spheroid["hypothesis"] == "oblate"
    assert axial_diff_deg(r.phi_deg, 60) < 5.0


def test_an_unknown_rule_is_a_clear_error(tilted):
    mask, depth = tilted
    with pytest.raises(ValueError, match="on_conflict"):
        estimate_pose(mask, depth, INTR, theta_mode="conjugate", conjugate_kwargs={"on_conflict": "vote"})


def test_an_unknown_rule_is_an_error_before_any_depth_is_read(tilted):
    mask, depth = tilted
    from tomatovision.estimators.pose_conjugate import conjugate_axis

    with pytest.raises(ValueError, match="weak_vs_prior"):  # no depth at all: it would return None otherwise
        conjugate_axis(mask, np.zeros_like(depth), INTR, weak_vs_prior="bogus")
