"""Pose evaluation: phi (eq. 1) and theta (eqs. 2 / 7) of hybrid-visual-servo-cherry-tomato.txt against the labels.

Scored fruits: :class:`~.protocol.PoseProtocol` (elongated, >= 90 % visible, |theta| <= 60 deg). theta_mode
variants: "metric" (default), "eq7", "eq2-pixels" (the literal eq. 2, what it costs) come from one estimator
call (``PoseEstimate.theta_modes``); "spheroid" (ours) is a second call. Errors:

* phi: ``conventions.axial_diff_deg(pred, label)`` (180-degree periodic), in [0, 90];
* theta: both axes are sign-normalised to point down the image (a_y > 0; the estimator's P1 is the lower
  point). When the predicted and labelled image directions differ by more than 90 deg before wrapping
  (``cos(phi_pred - phi_label) < 0``, a near-horizontal axis whose "lower" end swapped), the two axes point
  opposite ways and the predicted theta is negated before ``|pred - label|`` (``theta_flipped`` in the table).

The conjugate mode also gets the fruit's peduncle (ground truth: its own instances by ``fruit_id``; a model's
masks: the union of the predicted peduncles and the other fruits' masks, associated in
:mod:`..estimators.pose_peduncle`; ``peduncle_source="union"`` gives ground-truth masks the union of the
ground-truth peduncles, which simulates a model's).
``flip_share``: the share of estimated fruits whose phi error exceeds 45 deg (a prolate / oblate confusion).
Refusals (a reason starting "ambiguous": the estimator's cues cannot tell prolate from oblate) are counted apart
(``n_refused``, ``refusal_share`` of the scored fruits, ``refusal_reasons``), beside ``coverage`` (share answered),
the MAE with each refusal a 90-deg miss and what the refused guesses would have scored.

A failed estimate (ok=False or no matched mask) is excluded from the error statistics and counted in
``failure_rate``.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..conventions import axial_diff_deg
from ..estimators.pose import estimate_pose
from ..estimators.pose_peduncle import MAX_GAP_PX
from ..instances import decode_mask
from .base import EvaluationResult, Evaluator, WorstK, fruit_ids, reason_counts
from .bootstrap import N_RESAMPLES, bootstrap_stats, p90, wilson
from .crop import fruit_crop
from .protocol import Exclusions, PoseProtocol, bin_label, distance_bin, elongation, shape_of

PAPER_MODES = ("metric", "eq7", "eq2-pixels")
MODES = PAPER_MODES + ("spheroid", "conjugate")
PRIMARY = "conjugate"
STATS = {"mae": np.mean, "median": np.median, "p90": p90}
PEDUNCLE_SOURCES = ("auto", "union")  # auto: own instances with gt masks, the union with a model's; union: always
FLIP_DEG = 45.0  # a phi error above this is a prolate / oblate confusion (the two hypotheses are 90 deg apart)
REFUSAL_PREFIX = "ambiguous"  # an estimator's refusal: its cues cannot tell prolate from oblate
MISS_DEG = 90.0  # a refusal's error in the *_refused_as_miss figures (the largest axial phi error)


def _num(x, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def theta_error(theta_pred: float, theta_label: float, phi_pred: float, phi_label: float) -> tuple[float, bool]:
    """|theta error| (deg) after aligning the axis' sign with the label's (module doc); (error, flipped)."""
    flipped = math.cos(math.radians(phi_pred - phi_label)) < 0.0
    t = -theta_pred if flipped else theta_pred
    return abs(t - theta_label), flipped


class PoseEvaluation(EvaluationResult):
    task = "pose"

    @property
    def modes(self) -> dict[str, dict]:
        """theta mode -> {phi_mae_deg, theta_mae_deg, ci95, n_ok, flip_share, ...}."""
        return self.metrics.get("modes", {})

    @property
    def primary(self) -> str | None:
        return self.metrics.get("primary")

    def __str__(self) -> str:
        from .report_table import fmt

        m = self.metrics
        lines = [super().__str__(), "",
                 f"prolate/oblate flips: share of the estimated (ok) scored fruits with phi error > {FLIP_DEG:g} deg "
                 "[95 % Wilson CI]"]
        for mode, v in m["modes"].items():
            lines.append(f"  {mode:<11s} {fmt(v.get('flip_share'), v['ci95'].get('flip_share'), 3)}"
                         f"  ({v.get('n_flips', 0)} of {v['n_ok']})")
        refusing = {k: v for k, v in m["modes"].items() if v.get("n_refused")}
        lines += ["", f"refusals ('{REFUSAL_PREFIX}': the cues cannot tell prolate from oblate): share of the scored "
                  f"fruits [95 % Wilson CI], coverage (share answered), the MAE over answered and refused fruits with "
                  f"each refusal a {MISS_DEG:g}-deg miss"]
        for mode, v in m["modes"].items():
            if mode not in refusing and mode != m.get("primary"):
                continue
            lines.append(f"  {mode:<11s} {fmt(v.get('refusal_share'), v['ci95'].get('refusal_share'), 3)}"
                         f"  ({v.get('n_refused', 0)} of {v['n']} refused; coverage {v.get('coverage') or 0:.3f})"
                         f"  MAE with refusals as misses: phi {_num(v.get('phi_mae_refused_as_miss_deg'))} / theta "
                         f"{_num(v.get('theta_mae_refused_as_miss_deg'))} deg; refused guesses that were flips: "
                         f"{v.get('n_flips_refused', 0)}")
            for why, k in (v.get("refusal_reasons") or {}).items():
                lines.append(f"      {k:4d}  {why}")
        return "\n".join(lines)

    def plot(self, out_dir) -> list[Path]:
        from . import plots

        return plots.pose_plots(self, Path(out_dir))


class PoseEvaluator(Evaluator):
    """phi / theta errors per theta_mode on the fruits the pose protocol scores."""

    task = "pose"
    needs_depth = True

    def __init__(self, theta_modes=MODES, *, protocol: PoseProtocol | None = None, estimator_kwargs=None,
                 n_resamples: int = N_RESAMPLES, seed: int = 0, gallery_k: int = 12, use_peduncle: bool = True,
                 peduncle_source: str = "auto", use_calyx: bool = True):
        bad = [m for m in theta_modes if m not in MODES]
        if bad or not theta_modes:
            raise ValueError(f"theta modes must be among {MODES}, got {tuple(theta_modes)}")
        self.modes = tuple(theta_modes)
        self.protocol = protocol or PoseProtocol()
        self.estimator_kwargs = dict(estimator_kwargs or {})
        self.use_peduncle = bool(use_peduncle)  # conjugate mode: the peduncle's attachment (module doc)
        self.use_calyx = bool(use_calyx)  # ground-truth masks: the fruit's own calyx where no peduncle is in reach
        if peduncle_source not in PEDUNCLE_SOURCES:
            raise ValueError(f"peduncle_source must be one of {PEDUNCLE_SOURCES}, got {peduncle_source!r}")
        self.peduncle_source = peduncle_source
        self.n_resamples, self.seed, self.gallery_k = int(n_resamples), int(seed), int(gallery_k)
        super().__init__()

    def reset(self) -> None:
        self._reset_common()
        self.rows: list[dict] = []
        self.exclusions = Exclusions()
        self.worst = {m: WorstK(self.gallery_k) for m in self.modes}

    def _estimate(self, crop, mask_c, peduncle_c=None, others_c=None, calyx_c=None) -> dict:
        """mode -> (phi, theta, PoseEstimate): one call for all paper modes, one per 3-D axis mode."""
        out = {}
        kw = dict(self.estimator_kwargs)
        paper_modes = [m for m in self.modes if m in PAPER_MODES]
        if paper_modes:
            first = paper_modes[0]
            r = estimate_pose(mask_c, crop.depth, crop.intrinsics, theta_mode=first, **kw)
            for m in paper_modes:
                if m == first or not r.ok:
                    out[m] = (r.phi_deg, r.theta_deg, r)
                elif m in r.theta_modes:
                    out[m] = (r.phi_image_deg, float(r.theta_modes[m]), r)
                else:  # an estimator without the shared table: ask it per mode
                    rm = estimate_pose(mask_c, crop.depth, crop.intrinsics, theta_mode=m, **kw)
                    out[m] = (rm.phi_deg, rm.theta_deg, rm)
        for m in self.modes:  # the 3-D axis modes (ours): one call each
            if m not in PAPER_MODES:
                extra = ({"peduncle_mask": peduncle_c, "other_fruits_mask": others_c, "calyx_mask": calyx_c}
                         if m == "conjugate" and self.use_peduncle else {})
                r = estimate_pose(mask_c, crop.depth, crop.intrinsics, theta_mode=m, **kw, **extra)
                out[m] = (r.phi_deg, r.theta_deg, r)
        return out

    def _peduncles(self, sample, fms, cls: str = "peduncle"):
        """fruit_id -> its peduncle (or calyx) instances (ground truth: its own, by ``fruit_id``), or None -> the
        union of the predicted peduncles (a model's carry no fruit id: the estimator associates them by
        proximity; nor a calyx class)."""
        if fms.source != "gt" or self.peduncle_source == "union":
            return None
        own: dict[int, list] = {}
        for inst in sample.instances.of_class(cls):
            if inst.fruit_id is not None:
                own.setdefault(inst.fruit_id, []).append(inst)
        return own

    def _peduncle_crop(self, own, fms, fruit_id, crop, union: bool = True):
        if not self.use_peduncle:
            return None
        if own is None:
            return crop.cut(fms.peduncle()) if union else None
        insts = own.get(fruit_id)
        if not insts:
            return None
        m = decode_mask(insts[0].rle)
        for inst in insts[1:]:
            m |= decode_mask(inst.rle)
        return crop.cut(m)

    def process(self, sample, predictions=None) -> None:
        fms = self._begin_frame(sample, predictions)
        own = self._peduncles(sample, fms) if self.use_peduncle and "conjugate" in self.modes else None
        own_calyx = (self._peduncles(sample, fms, "calyx") if own is not None and self.use_calyx else None)
        for lab in sample.fruits:
            if not self.exclusions.check(self.protocol.rules(lab)):
                continue
            fm = fms.fruit(lab.fruit_id)
            row = fruit_ids(sample, lab, fm)
            row.update({"phi_label": round(lab.phi_deg, 4), "theta_label": round(lab.theta_deg, 4),
                        "elongation": round(elongation(lab), 4), "fruit_shape": shape_of(lab)})
            # the margin holds the peduncle pixels up to MAX_GAP_PX from the fruit (where it meets the fruit)
            pad = 4 + int(math.ceil(MAX_GAP_PX))
            crop = fruit_crop(sample.frame, fm.bbox, grow=0.0, pad=pad) if fm.matched else None
            want = crop is not None and "conjugate" in self.modes
            ped = self._peduncle_crop(own, fms, lab.fruit_id, crop) if want else None
            cal = self._peduncle_crop(own_calyx, fms, lab.fruit_id, crop, union=False) if want else None
            others = None
            if want and own is None and self.use_peduncle:  # the union: association needs the other fruits
                others = np.zeros(crop.cut(fm.mask).shape, bool)
                for lab2 in sample.fruits:
                    fm2 = fms.fruit(lab2.fruit_id) if lab2.fruit_id != lab.fruit_id else None
                    if fm2 is not None and fm2.matched:
                        others |= crop.cut(fm2.mask)
            est = self._estimate(crop, crop.cut(fm.mask), ped, others, cal) if crop is not None else {}
            for m in self.modes:
                if m not in est:
                    row.update({f"{m}.ok": False, f"{m}.reason": "no predicted fruit matched (IoU >= 0.5)"})
                    continue
                phi, theta, r = est[m]
                refused = r.reason.startswith(REFUSAL_PREFIX)
                row.update({f"{m}.ok": bool(r.ok), f"{m}.reason": r.reason, f"{m}.refused": refused})
                if refused and r.spheroid and "guess_phi_deg" in r.spheroid:  # what it would have said
                    gphi, gth = r.spheroid["guess_phi_deg"], r.spheroid["guess_theta_deg"]
                    row.update({f"{m}.guess_phi_err_deg": round(axial_diff_deg(gphi, lab.phi_deg), 4),
                                f"{m}.guess_theta_err_deg": round(theta_error(gth, lab.theta_deg, gphi,
                                                                              lab.phi_deg)[0], 4),
                                f"{m}.decided_by": r.spheroid.get("decided_by")})
                if not r.ok:
                    continue
                te, flipped = theta_error(theta, lab.theta_deg, phi, lab.phi_deg)
                pe = axial_diff_deg(phi, lab.phi_deg)
                row.update({f"{m}.phi_pred": round(phi, 4), f"{m}.theta_pred": round(theta, 4),
                            f"{m}.phi_err_deg": round(pe, 4), f"{m}.theta_err_deg": round(te, 4),
                            f"{m}.theta_flipped": flipped})
                if r.spheroid:
                    row[f"{m}.hypothesis"] = r.spheroid.get("hypothesis")
                    if "decided_by" in r.spheroid:  # conjugate: peduncle | gradient | prior
                        row[f"{m}.decided_by"] = r.spheroid["decided_by"]
                self.worst[m].offer(max(pe, te), lambda r=r, m=m, phi=phi, theta=theta, pe=pe, te=te: _gallery_item(
                    sample, lab, fm, crop, r, m, phi, theta, pe, te))
            self.rows.append(row)

    def result(self) -> PoseEvaluation:
        df = pd.DataFrame(self.rows)
        kw = dict(n_resamples=self.n_resamples, seed=self.seed)
        modes = {m: _mode_metrics(df, m, kw) for m in self.modes}
        primary = PRIMARY if PRIMARY in modes else self.modes[0]
        p = self.protocol
        prot = {**self.exclusions.to_dict(), "n_scored": len(df),
                "rules": {"min_elongation": p.min_elongation, "min_visible_fraction": p.min_visible,
                          "max_abs_theta_deg": p.max_abs_theta_deg}}
        pm = modes[primary]
        top = {k: pm[k] for k in ("phi_mae_deg", "phi_median_deg", "phi_p90_deg", "theta_mae_deg",
                                   "theta_median_deg", "theta_p90_deg", "flip_share", "n_flips", "refusal_share",
                                   "n_refused", "coverage", "phi_mae_refused_as_miss_deg",
                                   "theta_mae_refused_as_miss_deg", "ci95", "n", "n_ok", "failure_rate")}
        metrics = {**self._header(self.n_resamples, self.seed), "protocol": prot, "primary": primary, **top,
                   "modes": modes, "paper": {"source": "hybrid-visual-servo-cherry-tomato.txt",
                                             "note": "the paper reports no pose error figures"}}
        return PoseEvaluation(df, metrics, {m: w.items() for m, w in self.worst.items()})


def _gallery_item(sample, lab, fm, crop, r, mode, phi, theta, pe, te) -> dict:
    return {"image_id": sample.image_id, "fruit_id": lab.fruit_id, "mode": mode, "rgb": crop.frame.rgb.copy(),
            "mask": crop.cut(fm.mask).copy(), "centroid": r.centroid, "p1": r.p1, "p2": r.p2,
            "phi_pred": phi, "theta_pred": theta, "phi_label": lab.phi_deg, "theta_label": lab.theta_deg,
            "phi_err": pe, "theta_err": te, "shape": shape_of(lab)}


def _errors_block(g: pd.DataFrame, m: str, kw) -> dict:
    out = {}
    ci = {}
    for q in ("phi", "theta"):
        col = f"{m}.{q}_err_deg"
        vals = g[col].dropna().to_numpy(float) if col in g else np.zeros(0)
        ivs = bootstrap_stats(vals, STATS, **kw)
        for s, iv in ivs.items():
            out[f"{q}_{s}_deg"] = iv.value
            ci[f"{q}_{s}_deg"] = None if iv.lo is None else [iv.lo, iv.hi]
    out["ci95"] = ci
    return out


def _mode_metrics(df: pd.DataFrame, m: str, kw) -> dict:
    n = len(df)
    ok = df[f"{m}.ok"].astype(bool) if n else pd.Series(dtype=bool)
    good = df[ok] if n else df
    block = _errors_block(good, m, kw)
    n_ok = int(ok.sum())
    flip = (good[f"{m}.phi_err_deg"].to_numpy(float) > FLIP_DEG) if n_ok else np.zeros(0, bool)
    iv = wilson(flip) if n_ok else None
    block["flip_share"] = float(flip.mean()) if n_ok else None
    block["ci95"]["flip_share"] = None if iv is None or iv.lo is None else [iv.lo, iv.hi]
    block["n_flips"] = int(flip.sum())
    res = {**block, "n": n, "n_ok": n_ok, "failure_rate": (1 - n_ok / n) if n else None,
           "failure_reasons": reason_counts(df.loc[~ok, f"{m}.reason"]) if n else {}}
    res.update(_refusals(df, m, good, kw))
    res["ci95"].update(res.pop("ci95_refusals"))
    if n_ok:
        t_pred = good[f"{m}.theta_pred"].to_numpy(float)
        t_lab = good["theta_label"].to_numpy(float)
        flips = good[f"{m}.theta_flipped"].astype(bool).to_numpy()
        t_al = np.where(flips, -t_pred, t_pred)
        den = float((t_lab * t_lab).sum())
        res["theta_gain"] = float((t_al * t_lab).sum() / den) if den > 0 else None  # slope through 0: pred ~ g label
        res["theta_sign_flips"] = int(flips.sum())
        res["theta_bias_deg"] = float(np.mean(t_al - t_lab))
    for key, col in (("by_shape", "fruit_shape"), ("by_fruit_type", "fruit_type")):
        res[key] = {str(k): {"n": len(g), **_small(g, m)} for k, g in good.groupby(col, sort=True)} if n_ok else {}
    res["by_distance"] = {}
    if n_ok:
        bins = good["distance_m"].map(lambda d: distance_bin(d))
        for b in sorted(set(bins)):
            g = good[bins == b]
            res["by_distance"][bin_label(*b)] = {"lo_m": b[0], "hi_m": b[1], "n": len(g), **_small(g, m)}
    return res


def _refusals(df: pd.DataFrame, m: str, good: pd.DataFrame, kw) -> dict:
    """Refusals ("ambiguous ..."): count, share of the scored fruits (Wilson CI), coverage (share answered), the
    MAE over the answered and refused fruits with each refusal a MISS_DEG miss, and what the refused guesses
    would have scored (their flips: a refusal is not a way to hide errors)."""
    n = len(df)
    col = f"{m}.refused"
    ref = df[col].eq(True) if n and col in df else pd.Series(False, index=df.index)
    n_ref = int(ref.sum())
    out = {"n_refused": n_ref, "refusal_share": n_ref / n if n else None,
           "coverage": float(df[f"{m}.ok"].astype(bool).mean()) if n else None,
           "refusal_reasons": reason_counts(df.loc[ref, f"{m}.reason"]) if n_ref else {}}
    iv = wilson(ref.to_numpy()) if n else None
    ci = {"refusal_share": None if iv is None or iv.lo is None else [iv.lo, iv.hi]}
    gcols = [f"{m}.guess_{q}_err_deg" for q in ("phi", "theta")]
    guess = df.loc[ref, gcols].to_numpy(float) if n_ref and all(c in df for c in gcols) else np.zeros((0, 2))
    for i, q in enumerate(("phi", "theta")):
        ans = good[f"{m}.{q}_err_deg"].to_numpy(float) if len(good) else np.zeros(0)
        miss = np.r_[ans, np.full(n_ref, MISS_DEG)]
        iv = bootstrap_stats(miss, {"mae": np.mean}, **kw)["mae"] if len(miss) else None
        out[f"{q}_mae_refused_as_miss_deg"] = None if iv is None else iv.value
        ci[f"{q}_mae_refused_as_miss_deg"] = None if iv is None or iv.lo is None else [iv.lo, iv.hi]
        both = np.r_[ans, guess[:, i]]
        out[f"{q}_mae_guessed_deg"] = float(np.nanmean(both)) if len(both) else None
    out["n_flips_refused"] = int((guess[:, 0] > FLIP_DEG).sum())
    out["ci95_refusals"] = ci
    return out


def _small(g: pd.DataFrame, m: str) -> dict:
    return {"phi_mae_deg": float(g[f"{m}.phi_err_deg"].mean()), "theta_mae_deg": float(g[f"{m}.theta_err_deg"].mean()),
            "phi_median_deg": float(g[f"{m}.phi_err_deg"].median()),
            "theta_median_deg": float(g[f"{m}.theta_err_deg"].median())}
