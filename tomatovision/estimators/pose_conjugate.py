"""``conjugate`` pose (ours): the growth axis from the silhouette's moments and the depth gradient over the mask.

For an ellipsoid seen along a line of sight, the midpoint between its front and back surfaces is a plane (the
conjugate diametral plane of the viewing direction), so the front-surface depth is that plane minus an even
function: a least-squares fit of depth over the mask recovers the plane's slope ``g`` exactly, from every
pixel rather than from two edge points. For a spheroid (semi-axes a along the axis, b across) tilted by theta
out of the image plane, ``g`` points along the axis' in-plane direction and

    |g| = (a^2 - b^2) sin(theta) cos(theta) / h^2,    h^2 = a^2 cos^2(theta) + b^2 sin^2(theta),

where h is the silhouette's half-length along that direction and b its half-width across (a prolate fruit;
for an oblate one the two swap). This is the quantity eq. (2) of hybrid-visual-servo-cherry-tomato.txt measures
as ``d_e / l`` (its tan(theta_hat)); inverting it gives the tilt itself:

    tan(theta) = |g| h^2 / (h^2 - b^2).

The in-plane direction is the silhouette's long side (prolate) or short side (oblate). Two cues vote: the point
where the fruit's peduncle meets it (:mod:`.pose_peduncle`; it lies on the axis' projection, so the hypothesis
whose direction is nearer the centroid-to-attachment direction wins), or, with no peduncle in reach, the
fruit's calyx (the same end of the axis); and the gradient (``g`` runs along the axis' projection, so the
hypothesis it is more nearly parallel to wins, when ``g`` is clear of noise and at least ``MIN_SLOPE``: a
fruit's cross-section is not quite round, and a few percent of asymmetry makes a slope of about 0.06 with no
tilt at all). When both vote and disagree the estimate is refused as ambiguous (``AMBIGUOUS_CONFLICT``: on
train a wrong peduncle association, the cause of most prolate / oblate flips with a model's masks); with one
vote it decides; with none a prior does (the hypothesis whose axis is nearer the vertical: fruit hang),
unless a gradient below the floor but clear of noise says otherwise (refused: ``AMBIGUOUS_WEAK``) or, with
``refuse_prior_aniso``, the silhouette is elongated (refused: ``AMBIGUOUS_NO_CUE``). Where
the silhouette is nearly round its axes say little about phi: the in-plane direction is then blended with the
attachment direction, with the silhouette's weight ``k^2 / (k^2 + blend_k^2)``, k = (l1 - l2) / (l1 + l2) of
its covariance eigenvalues.

The inversion above blows up where ``h ~ b`` (a fruit seen near end-on). ``theta_fit="grid"`` (default)
therefore fits the tilt and the ratio a / b of a spheroid whose axis projects along the chosen direction to
three measurements at once, each over its standard error: the silhouette's half-length h (b is its
half-width), the conjugate slope and the relief ``t = a b / h`` (the front surface's depth below the
conjugate plane at the centre, fitted as ``z = z0 + g.x - t sqrt(1 - r^2)`` over the silhouette ellipse).
``theta_fit="inversion"`` keeps the closed form. Where the peduncle's attachment is known in 3-D
(:func:`.pose_peduncle.attachment_point` with depth), the line from the fruit's centre (the conjugate plane at
the silhouette's centre) to it lies along the growth axis, so the grid fit adds the angle between the model's
axis and that line over ``att_sd_deg`` (7 deg) as a fourth term: it fixes the tilt's sign and size where the
three measurements leave it loose (a near-round silhouette). All of it is done in the line-of-sight frame, so
phi and theta are perspective-correct.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from ..camera import CameraIntrinsics
from ..conventions import normalise_axis

MIN_SLOPE = 0.12  # a depth gradient below this slope does not vote prolate vs oblate (train split; module doc)


def los_frame(c: np.ndarray) -> np.ndarray:
    """Rotation whose columns are x', y', z' with z' along the line of sight to ``c`` and x' horizontal."""
    z = c / np.linalg.norm(c)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], -1)


def conjugate_axis(mask: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, *, erode_px: int = 1,
                   prior: str = "hanging", min_sigmas: float = 3.0, decide_sigmas: float = 3.0,
                   attachment: tuple[float, float] | None = None, min_attach_frac: float = 0.3,
                   blend_k: float = 0.1, max_tilt_deg: float = 90.0, theta_fit: str = "grid",
                   grid_kw: dict | None = None, attachment_xyz=None, min_slope: float = MIN_SLOPE,
                   on_conflict: str = "refuse", refuse_prior_aniso: float = math.inf,
                   attachment_source: str = "peduncle", weak_vs_prior: str = "refuse") -> dict | None:
    """The 3-D growth axis (camera frame) and the fit's facts; None when there is too little depth.

    prior: what decides prolate vs oblate when the depth gradient cannot: "hanging" (the hypothesis whose axis
    is nearer the image vertical: fruit hang from their peduncles), "prolate" or "oblate". The gradient decides
    when it is ``min_sigmas`` standard errors from zero and the two hypotheses' residual cross-components differ
    by ``decide_sigmas`` standard errors (3 and 3: chosen on the val split). attachment: (u, v) where the
    peduncle meets the fruit (:func:`.pose_peduncle.attachment_point`), used when it lies at least
    ``min_attach_frac`` semi-minor axes from the centre; it decides first, and ``blend_k`` (0.1, train split)
    sets how much it steers phi of near-round silhouettes. max_tilt_deg caps |theta| of the closed-form
    inversion (90: no cap). theta_fit: "grid" (default) or "inversion" (module doc); grid_kw: the grid fit's
    error scales (:func:`_grid_tilt`; rel_h 0.03, rel_t 0.1, min_s_sd 0.03, t_scale 1.05, att_sd_deg 7 chosen
    on the train split; att_sd_deg 0 turns the attachment prior off). attachment_xyz: the attachment in 3-D
    (camera frame, metres), the grid fit's prior; used when its distance from the centre is between
    ``att_min`` silhouette half-widths and ``att_max`` half-lengths (0.5 and 3). attachment_source: "peduncle"
    or "calyx" (``decided_by``). min_slope: the gradient votes only at this slope or more. on_conflict: the
    attachment and the gradient disagree: "refuse" (``ambiguous`` holds the reason; the axis is the
    attachment's guess), "peduncle" (the attachment wins, the old rule) or "gradient". refuse_prior_aniso: with
    neither cue, refuse a silhouette of anisotropy above this (inf: the prior decides). weak_vs_prior:
    "refuse" (a significant gradient below the floor against the prior) or "off". Module doc.
    """
    if on_conflict not in ON_CONFLICT or weak_vs_prior not in ("refuse", "off"):
        raise ValueError(f"on_conflict must be one of {ON_CONFLICT} and weak_vs_prior 'refuse' or 'off', got "
                         f"{on_conflict!r}, {weak_vs_prior!r}")
    m = np.asarray(mask, bool)
    k = 2 * erode_px + 1
    inner = cv2.erode(m.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)
    ok = inner & (depth > 0)
    if ok.sum() < 12:
        ok = m & (depth > 0)
    if ok.sum() < 12:
        return None
    v, u = np.nonzero(ok)
    p = intrinsics.backproject(np.stack([u, v], -1), depth[v, u].astype(np.float64))
    c0 = np.median(p, axis=0)
    rot = los_frame(c0)
    q = (p - c0) @ rot  # line-of-sight frame
    # silhouette: every mask pixel's ray met with the plane through c0 across the line of sight
    sv, su = np.nonzero(m)
    rays = np.stack([(su - intrinsics.cx) / intrinsics.fx, (sv - intrinsics.cy) / intrinsics.fy,
                     np.ones(len(su))], -1)
    zl = rot[:, 2]
    s = rays * ((c0 @ zl) / (rays @ zl))[:, None]
    sil = ((s - c0) @ rot)[:, :2]
    mu = sil.mean(0)
    lam, vec = np.linalg.eigh(np.cov((sil - mu).T))
    lam = np.maximum(lam, 1e-12)
    semi_minor, semi_major = 2 * np.sqrt(lam)  # a uniform elliptic disc has variance semi-axis^2 / 4
    e_minor, e_major = vec[:, 0], vec[:, 1]
    # depth = conjugate plane + even terms, centred on the silhouette centre
    x, y = q[:, 0] - mu[0], q[:, 1] - mu[1]
    a = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], -1)
    beta, *_ = np.linalg.lstsq(a, q[:, 2], rcond=None)
    res = q[:, 2] - a @ beta
    dof = max(len(x) - 6, 1)
    cov = (res @ res / dof) * np.linalg.pinv(a.T @ a)
    g = beta[1:3]
    g_sd = math.sqrt(max(cov[1, 1] + cov[2, 2], 1e-18) / 2)
    sig = np.cov((sil - mu).T)
    tan_max = math.tan(math.radians(max_tilt_deg)) if max_tilt_deg < 90 else math.inf
    hyps = {}
    for name, e, e_perp in (("prolate", e_major, e_minor), ("oblate", e_minor, e_major)):
        axis, tan_t = _tilted_axis(e, sig, g, rot, name == "prolate", tan_max)
        hyps[name] = {"axis": axis, "perp": abs(float(g @ e_perp)), "tan_theta": tan_t, "e": e}
    g_norm = float(np.linalg.norm(g))
    att = None
    if attachment is not None:  # the peduncle's attachment lies on the growth axis' projection
        ra = np.array([(attachment[0] - intrinsics.cx) / intrinsics.fx, (attachment[1] - intrinsics.cy) / intrinsics.fy,
                       1.0])
        sa = ra * ((c0 @ zl) / (ra @ zl))
        da = ((sa - c0) @ rot)[:2] - mu
        if np.linalg.norm(da) > min_attach_frac * semi_minor:
            att = da / np.linalg.norm(da)
            for name, e in (("prolate", e_major), ("oblate", e_minor)):
                hyps[name]["attach_cos"] = abs(float(att @ e))
    aniso = float((lam[1] - lam[0]) / (lam[1] + lam[0]))
    g_angle = _angle_to_major(g, e_major)
    grad_sig = g_norm > min_sigmas * g_sd and abs(hyps["prolate"]["perp"] - hyps["oblate"]["perp"]) > decide_sigmas * g_sd
    grad_clear = grad_sig and g_norm >= min_slope
    choice, why, ambiguous = _decide(hyps, att is not None, grad_sig, grad_clear, aniso, prior, on_conflict,
                                     refuse_prior_aniso, weak_vs_prior == "refuse", attachment_source)
    axis, tan_t = hyps[choice]["axis"], hyps[choice]["tan_theta"]
    w_sil = 1.0
    if att is not None and blend_k > 0:  # near-round silhouette: its axes say little, the attachment more
        w_sil = aniso * aniso / (aniso * aniso + blend_k * blend_k)
        e_h = hyps[choice]["e"]
        e_h = e_h if e_h @ att >= 0 else -e_h
        e = w_sil * e_h + (1.0 - w_sil) * att
        if np.linalg.norm(e) > 1e-9:
            axis, tan_t = _tilted_axis(e / np.linalg.norm(e), sig, g, rot, choice == "prolate", tan_max)
    center, att_info = None, None
    if theta_fit == "grid":  # the tilt that best explains silhouette length, conjugate slope and relief together
        e_fin = _inplane(axis, rot)
        att3 = None if attachment_xyz is None else (np.asarray(attachment_xyz, float) - c0) @ rot
        th, relief, z0, att_info = _grid_tilt(e_fin, sig, g, g_sd, q, mu, choice == "prolate", att=att3,
                                              **(grid_kw or {}))
        if th is not None:
            tan_t = math.tan(th)
            axis = normalise_axis(rot @ np.r_[math.cos(th) * e_fin, math.sin(th)])
            center = c0 + rot @ np.r_[mu, z0]
    return {"axis": axis, "tan_theta": tan_t, "hypothesis": choice, "decided_by": why, "gradient": g.tolist(),
            "gradient_sd": g_sd, "anisotropy": aniso, "silhouette_weight": w_sil,
            "semi_axes_m": (float(semi_major), float(semi_minor)), "n_points": int(len(x)),
            "center": None if center is None else [float(t) for t in center], "attachment_prior": att_info,
            "gradient_angle_deg": g_angle, "gradient_norm": g_norm, "gradient_clear": bool(grad_clear),
            "attach_angle_deg": None if att is None else _angle_to_major(att, e_major), "ambiguous": ambiguous}


ON_CONFLICT = ("refuse", "peduncle", "gradient")
AMBIGUOUS_CONFLICT = "ambiguous: the attachment (peduncle or calyx) and the depth gradient disagree (prolate / oblate)"
AMBIGUOUS_WEAK = "ambiguous: a depth gradient below the slope floor and the hanging prior disagree (prolate / oblate)"
AMBIGUOUS_NO_CUE = "ambiguous: no attachment (peduncle or calyx) and no clear depth gradient (prolate / oblate)"


def _decide(hyps: dict, have_att: bool, grad_sig: bool, grad_clear: bool, aniso: float, prior: str,
            on_conflict: str, refuse_prior_aniso: float, refuse_weak: bool,
            att_source: str = "peduncle") -> tuple[str, str, str]:
    """Prolate or oblate: (choice, decided_by, ambiguous reason or ""). The attachment and a clear depth
    gradient (``grad_clear``: significant and above the slope floor) each vote; when both vote and disagree,
    ``on_conflict`` says: "refuse" (ambiguous), "peduncle" or "gradient" wins. With neither, the prior decides;
    refused when a significant gradient below the floor says otherwise (``refuse_weak``) or the silhouette's
    anisotropy exceeds ``refuse_prior_aniso`` (where the two hypotheses' phi differ by 90 deg)."""
    ped = max(hyps, key=lambda n: hyps[n]["attach_cos"]) if have_att else None
    weak = min(hyps, key=lambda n: hyps[n]["perp"]) if grad_sig else None
    grad = weak if grad_clear else None
    if ped is not None and grad is not None and ped != grad:
        if on_conflict == "gradient":
            return grad, "gradient", ""
        return ped, att_source, AMBIGUOUS_CONFLICT if on_conflict == "refuse" else ""
    if ped is not None:
        return ped, att_source, ""
    if grad is not None:
        return grad, "gradient", ""
    if prior == "hanging":  # a fruit hangs from its peduncle: its axis is nearer the vertical than not
        choice = max(hyps, key=lambda n: abs(hyps[n]["axis"][1]))
    else:
        choice = prior
    if refuse_weak and weak is not None and weak != choice:  # a weak gradient against the prior: a guess
        return choice, "prior", AMBIGUOUS_WEAK
    return choice, "prior", AMBIGUOUS_NO_CUE if aniso > refuse_prior_aniso else ""


def _angle_to_major(d, e_major) -> float:
    n = float(np.linalg.norm(d))
    return float(np.degrees(np.arccos(min(1.0, abs(float(d @ e_major)) / n)))) if n > 0 else 45.0


def _tilted_axis(e: np.ndarray, sig: np.ndarray, g: np.ndarray, rot: np.ndarray, prolate: bool,
                 tan_max: float = math.inf):
    """The 3-D axis (camera frame) whose projection runs along the unit in-plane direction ``e`` (line-of-sight
    frame), tilted by the inversion of the conjugate slope ``g @ e`` (module doc); (axis, tan_theta).

    h and b are the silhouette's half-length along ``e`` and half-width across it (from its covariance
    ``sig``); a prolate axis has h >= b, an oblate one h <= b, so a near-round silhouette that says otherwise
    is taken as round (the tilt then follows the slope's sign, capped)."""
    e_perp = np.array([-e[1], e[0]])
    h2, b2 = 4.0 * float(e @ sig @ e), 4.0 * float(e_perp @ sig @ e_perp)
    slope = float(g @ e)
    denom = h2 - b2
    if (denom > 1e-12) if prolate else (denom < -1e-12):
        tan_t = slope * h2 / denom
    else:
        tan_t = math.copysign(math.inf, slope if prolate else -slope)
    tan_t = max(-tan_max, min(tan_max, tan_t))
    theta = math.atan(tan_t)
    return normalise_axis(rot @ np.r_[math.cos(theta) * e, math.sin(theta)]), tan_t


def _inplane(axis: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Unit in-plane (line-of-sight frame) direction of a 3-D axis."""
    a = axis @ rot
    n = math.hypot(a[0], a[1])
    return np.array([a[0], a[1]]) / n if n > 1e-12 else np.array([0.0, 1.0])


def _grid_tilt(e, sig, g, g_sd, q, mu, prolate, *, rel_h=0.03, rel_t=0.1, min_s_sd=0.03, t_scale=1.05,
               max_ratio=2.0, n_theta=171, n_ratio=41, att=None, att_sd_deg=7.0, att_loss="l2",
               att_min=0.5, att_max=3.0):
    """Tilt (radians) of a spheroid whose axis projects along ``e``: grid over tilt and a / b, scoring the
    silhouette half-length h along e, the conjugate slope g @ e and the relief t (the depth between the
    silhouette's plane and the front surface at its centre), each against its standard error. b is the
    silhouette's half-width across e. att: the peduncle's 3-D attachment (line-of-sight frame, relative to the
    frame's origin c0): the angle between the model's axis and the centre-to-attachment line over att_sd_deg is
    added (att_loss "l2", or "cauchy"). Returns (theta, t, z0, info) or (None, t, z0, None); z0 is the
    conjugate plane's depth at the silhouette's centre (the fruit's centre), info the prior's facts."""
    e_perp = np.array([-e[1], e[0]])
    h = 2.0 * math.sqrt(max(float(e @ sig @ e), 1e-12))
    b = 2.0 * math.sqrt(max(float(e_perp @ sig @ e_perp), 1e-12))
    x, y = q[:, 0] - mu[0], q[:, 1] - mu[1]
    xe, ye = x * e[0] + y * e[1], x * e_perp[0] + y * e_perp[1]
    rr = np.clip(1.0 - (xe / h) ** 2 - (ye / b) ** 2, 0.0, None)
    a_mat = np.stack([np.ones_like(x), x, y, -np.sqrt(rr)], -1)
    beta, *_ = np.linalg.lstsq(a_mat, q[:, 2], rcond=None)
    t = float(beta[3]) * t_scale
    if not t > 0:
        return None, t, float(beta[0]), None
    s = float(g @ e)
    th = np.radians(np.linspace(-85, 85, n_theta))[:, None]
    ratio = np.linspace(1.0, max_ratio, n_ratio) if prolate else np.linspace(1.0 / max_ratio, 1.0, n_ratio)
    a = b * ratio[None, :]
    c, sn = np.cos(th), np.sin(th)
    hp = np.sqrt(a * a * c * c + b * b * sn * sn)
    sp = (a * a - b * b) * sn * c / (hp * hp)
    tp = a * b / hp
    cost = ((hp - h) / (rel_h * h)) ** 2 + ((sp - s) / max(g_sd, min_s_sd)) ** 2 + ((tp - t) / (rel_t * t)) ** 2
    info = None
    if att is not None and att_sd_deg > 0:  # the line from the centre to the peduncle's attachment: the axis
        d = np.asarray(att, float) - np.r_[mu, beta[0]]
        nd = float(np.linalg.norm(d))
        info = {"distance_m": nd, "used": False}
        if att_min * b <= nd <= att_max * max(h, b):
            d = d / nd
            cos_a = np.abs(c * float(d[:2] @ e) + sn * float(d[2]))
            x2 = (np.degrees(np.arccos(np.clip(cos_a, 0.0, 1.0))) / att_sd_deg) ** 2
            cost = cost + (x2 if att_loss == "l2" else np.log1p(x2) * 2.0)
            dd = d if d[:2] @ e >= 0 else -d
            info.update(used=True, tilt_deg=float(np.degrees(math.atan2(dd[2], float(dd[:2] @ e)))))
    i, _ = np.unravel_index(int(np.argmin(cost)), cost.shape)
    return float(th[i, 0]), t, float(beta[0]), info
