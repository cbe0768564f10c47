"""Position evaluation: fruit-centre error of each method x region (soft-gripper-faster-rcnn-sphere-fit.txt III.B).

Scored: fruits with visible_fraction >= 0.5. Error = Euclidean distance of the estimated and labelled centres
(mm); bias = mean signed error along the line of sight to the labelled centre (mm, + = too far). Statistics
overall, in the headline range 0.15-0.5 m and per 10 cm bin of the fruit's distance, each beside the noise
floor: the Cramér-Rao bound of the centre under the dataset camera's depth-noise model, from the fruit's
visible pixels with depth (:func:`~tomatovision.estimators.noise_floor.noise_floor`; median of the per-fruit
median-error equivalents, and the RMS of the per-fruit RMSE bounds). A failed estimate (ok=False or no
matched mask) is left out of the error statistics and counted in ``failure_rate``.
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from ..camera import CAMERA_MODELS
from ..estimators.noise_floor import noise_floor
from ..estimators.position import METHODS as POSITION_METHODS
from ..estimators.position import REGIONS, estimate_positions
from ..depth_noise import DepthNoiseModel
from . import paper
from .base import EvaluationResult, Evaluator, WorstK, fruit_ids, reason_counts
from .bootstrap import N_RESAMPLES, bootstrap_stats, p90, rmse, wilson
from .crop import fruit_crop
from .protocol import Exclusions, PositionProtocol, bin_label, distance_bin

METHODS = tuple(POSITION_METHODS)  # bbox-mean (paper), cap-mean, sphere-lsq, sphere-ransac
STATS = {"median_mm": np.median, "mean_mm": np.mean, "rmse_mm": rmse, "p90_mm": p90}
MAX_EXTRA_FAILURE = 0.05  # the headline may fail on at most 5 points more of the fruits than the surest method
ABSURD_MM = 50.0  # an error beyond a fruit's diameter: the end-effector misses the fruit
MAX_ABSURD_SHARE = 0.01  # a method with more than 1 % absurd answers cannot be headline
WITHIN_MM = (5.0, 10.0)  # "located within" rates, failures counted as misses
SENTINEL_MM = 1e6  # a failure ranks as the worst error in the with-failures median


def combo(method: str, region: str) -> str:
    return f"{method}/{region}"


class PositionEvaluation(EvaluationResult):
    task = "position"

    @property
    def headline(self) -> dict:
        """The best eligible method's figures (``common``: fruits every method answered; ``with_failures``)."""
        return self.metrics.get("headline") or {}

    @property
    def methods(self) -> dict[str, dict]:
        """"method/region" -> {median_mm, mean_mm, rmse_mm, bias_mm, n_ok, failure_rate, ...}."""
        return self.metrics.get("methods", {})

    @property
    def paper(self) -> dict:
        return self.metrics.get("paper", {})

    def plot(self, out_dir) -> list[Path]:
        from . import plots

        return plots.position_plots(self, Path(out_dir))


class PositionEvaluator(Evaluator):
    """Centre errors of every method x region, with the per-fruit noise floor beside them.

    camera: depth-noise model name used when an image's ``intrinsics.model`` is not a known camera (the runner
    passes the dataset's ``info.camera``); noise_scale multiplies its RMS (``info.noise_scale``).
    """

    task = "position"
    needs_depth = True

    def __init__(self, methods=METHODS, regions=REGIONS, *, protocol: PositionProtocol | None = None,
                 camera: str | None = None, noise_scale: float = 1.0, noise_floor_samples: int = 20000,
                 estimator_kwargs=None, n_resamples: int = N_RESAMPLES, seed: int = 0, gallery_k: int = 12):
        bad = [m for m in methods if m not in METHODS] + [r for r in regions if r not in REGIONS]
        if bad or not methods or not regions:
            raise ValueError(f"methods must be among {METHODS} and regions among {REGIONS}, got "
                             f"{tuple(methods)} x {tuple(regions)}")
        self.methods, self.regions = tuple(methods), tuple(regions)
        self.protocol = protocol or PositionProtocol()
        self.camera, self.noise_scale = camera, float(noise_scale)
        self.noise_floor_samples = int(noise_floor_samples)
        self.estimator_kwargs = dict(estimator_kwargs or {})
        self.n_resamples, self.seed, self.gallery_k = int(n_resamples), int(seed), int(gallery_k)
        super().__init__()

    @property
    def combos(self) -> list[str]:
        return [combo(m, r) for m in self.methods for r in self.regions]

    def bind(self, ds, model=None, score_threshold=None) -> None:
        """Check the dataset, then take its camera and noise scale (``info.camera`` / ``info.noise_scale``)."""
        super().bind(ds, model, score_threshold)
        self.camera = self.camera or self.context.get("camera")
        self.noise_scale = self.context.get("noise_scale", self.noise_scale)

    def reset(self) -> None:
        self._reset_common()
        self.rows: list[dict] = []
        self.exclusions = Exclusions()
        self.worst = {c: WorstK(self.gallery_k) for c in self.combos}
        self._noise: dict[str, DepthNoiseModel | None] = {}
        self.noise_cameras: Counter = Counter()

    def noise_model(self, intrinsics) -> tuple[DepthNoiseModel | None, str]:
        """The depth-noise model of an image: its intrinsics.model, else the dataset camera; (None, why) if unknown."""
        name = intrinsics.model if intrinsics.model in CAMERA_MODELS else self.camera
        if name not in CAMERA_MODELS:
            return None, (f"no noise model: intrinsics.model {intrinsics.model!r} and dataset camera "
                          f"{self.camera!r} are not known cameras {sorted(CAMERA_MODELS)}")
        if name not in self._noise:
            self._noise[name] = DepthNoiseModel.for_camera(name, self.noise_scale)
        return self._noise[name], name

    def process(self, sample, predictions=None) -> None:
        """Every method x region of every scored fruit of the frame, the sphere refinements of all of them
        solved together (:func:`~tomatovision.estimators.position.estimate_positions`)."""
        fms = self._begin_frame(sample, predictions)
        frame = sample.frame
        noise, cam = self.noise_model(frame.intrinsics)
        fruits, requests = [], []
        for lab in sample.fruits:
            if not self.exclusions.check(self.protocol.rules(lab)):
                continue
            fm = fms.fruit(lab.fruit_id)
            row = fruit_ids(sample, lab, fm)
            row.update({"x_label": lab.center[0], "y_label": lab.center[1], "z_label": lab.center[2],
                        "radius_label_m": lab.radius_m})
            row.update(self._floor(sample, fms, lab, noise, cam))
            crop = fruit_crop(frame, fm.bbox, grow=0.0, pad=2) if fm.matched else None
            fruits.append((lab, fm, row, crop, len(requests)))
            if crop is not None:
                mask, box = crop.cut(fm.mask), crop.box(fm.bbox)
                shared: dict = {}  # this fruit's points per region: prepared once, fitted by every method
                requests += [dict(frame=crop.frame, mask=mask, bbox=box, method=m, region=reg, seed=self.seed,
                                  cache=shared, **self.estimator_kwargs) for m in self.methods for reg in self.regions]
        estimates = estimate_positions(requests)
        for lab, fm, row, crop, first in fruits:
            for i, k in enumerate(self.combos):
                if crop is None:
                    row.update({f"{k}.ok": False, f"{k}.reason": "no predicted fruit matched (IoU >= 0.5)"})
                    self.worst[k].offer(1e9, lambda k=k, lab=lab: _gallery_item(sample, lab, None, None, None, k))
                else:
                    self._record(sample, lab, fm, crop, row, k, estimates[first + i])
            self.rows.append(row)

    def _record(self, sample, lab, fm, crop, row, k, r) -> None:
        """One method x region's estimate of a fruit: its row's columns and its place in the worst gallery."""
        row.update({f"{k}.ok": bool(r.ok), f"{k}.reason": r.reason})
        if not r.ok:
            self.worst[k].offer(1e9, lambda: _gallery_item(sample, lab, fm, crop, r, k))
            return
        c_true = np.asarray(lab.center, float)
        e = np.asarray(r.center, float) - c_true
        err, bias = 1000.0 * float(np.linalg.norm(e)), 1000.0 * float(e @ (c_true / np.linalg.norm(c_true)))
        row.update({f"{k}.x": r.center[0], f"{k}.y": r.center[1], f"{k}.z": r.center[2],
                    f"{k}.radius_m": r.radius_m, f"{k}.err_mm": round(err, 4),
                    f"{k}.los_err_mm": round(bias, 4), f"{k}.n_points": r.n_points,
                    f"{k}.n_inliers": r.n_inliers})
        self.worst[k].offer(err, lambda: _gallery_item(sample, lab, fm, crop, r, k))

    def _floor(self, sample, fms, lab, noise, cam) -> dict:
        """Per-fruit noise floor from the ground-truth visible pixels that have depth."""
        out = {"noise_camera": cam if noise is not None else None, "floor_ok": False, "floor_median_mm": None,
               "floor_rmse_mm": None, "floor_pixels": 0}
        if noise is None:
            out["floor_reason"] = cam
            return out
        self.noise_cameras[cam] += 1
        gt = fms.gt_fruit(lab.fruit_id)
        inst = sample.instances.by_fruit(lab.fruit_id)
        if gt is None or inst is None:
            out["floor_reason"] = "no ground-truth mask"
            return out
        crop = fruit_crop(sample.frame, inst.bbox, grow=0.0, pad=2)
        sel = crop.cut(gt) & (crop.depth > 0)
        nf = noise_floor(lab, crop.intrinsics, noise, mask=sel, n_samples=self.noise_floor_samples, seed=self.seed)
        out.update({"floor_ok": bool(nf.ok), "floor_pixels": nf.n_pixels, "floor_reason": nf.reason})
        if nf.ok:
            out.update({"floor_median_mm": round(nf.median_mm, 5), "floor_rmse_mm": round(nf.rmse_mm, 5)})
        return out

    def result(self) -> PositionEvaluation:
        df = pd.DataFrame(self.rows)
        for k in self.combos:  # a method that answered no fruit (none matched) still has its columns
            for col in ("err_mm", "los_err_mm"):
                if len(df) and f"{k}.{col}" not in df:
                    df[f"{k}.{col}"] = np.nan
        kw = dict(n_resamples=self.n_resamples, seed=self.seed)
        p = self.protocol
        methods = {k: _combo_metrics(df, k, p, kw) for k in self.combos}
        compare = _headline_compare(df, self.combos, p, kw)
        best = _best(compare)
        floor_all = _floor_stats(df[df["floor_ok"].astype(bool)] if len(df) else df)
        prot = {**self.exclusions.to_dict(), "n_scored": len(df),
                "rules": {"min_visible_fraction": p.min_visible, "headline_range_m": list(p.headline_range_m),
                          "bin_m": p.bin_m}}
        headline = {"range_m": list(p.headline_range_m), "best": best,
                    "rule": (f"smallest median over the fruits every method answered, among the methods failing on at "
                             f"most {100 * MAX_EXTRA_FAILURE:g} points more fruits than the surest and with at most "
                             f"{100 * MAX_ABSURD_SHARE:g} % answers off by more than {ABSURD_MM:g} mm"),
                    "n_common": compare["n_common"], "n_in_range": compare["n"]}
        if best is not None:
            h = methods[best]["headline"]
            headline.update({k: h[k] for k in ("median_mm", "mean_mm", "rmse_mm", "bias_mm", "n", "n_ok",
                                                "failure_rate", "noise_floor_median_mm", "ratio_to_floor")})
            headline["ci95"] = h["ci95"]
            headline["common"] = compare["methods"][best]["common"]
            headline["with_failures"] = compare["methods"][best]["with_failures"]
        headline["compare"] = compare["methods"]
        paper_cmp = dict(paper.POSITION)
        same = combo(paper.POSITION["method"], paper.POSITION["region"])
        if same in methods:
            paper_cmp["ours_same_method"] = {"combo": same, "mean_mm": methods[same]["mean_mm"],
                                             "ci95": methods[same]["ci95"]["mean_mm"]}
        metrics = {**self._header(self.n_resamples, self.seed), "protocol": prot,
                   "noise_model": {"cameras": dict(self.noise_cameras), "noise_scale": self.noise_scale,
                                   "fallback_camera": self.camera, **floor_all},
                   "headline": headline, "methods": methods, "paper": paper_cmp}
        return PositionEvaluation(df, metrics, {k: w.items() for k, w in self.worst.items()})


def _gallery_item(sample, lab, fm, crop, r, k) -> dict:
    item = {"image_id": sample.image_id, "fruit_id": lab.fruit_id, "combo": k, "rgb": None,
            "label_center": tuple(lab.center), "label_radius": lab.radius_m, "ok": bool(r is not None and r.ok),
            "reason": "no predicted fruit matched" if r is None else r.reason}
    if crop is not None:
        item.update(rgb=crop.frame.rgb.copy(), mask=crop.cut(fm.mask).copy(), intrinsics=crop.intrinsics)
        if r is not None and r.ok:
            item.update(center=tuple(r.center), radius=r.radius_m,
                        err_mm=1000.0 * float(np.linalg.norm(np.subtract(r.center, lab.center))))
    return item


def _floor_stats(g: pd.DataFrame) -> dict:
    med = g["floor_median_mm"].dropna().to_numpy(float) if len(g) else np.zeros(0)
    rms = g["floor_rmse_mm"].dropna().to_numpy(float) if len(g) else np.zeros(0)
    return {"noise_floor_median_mm": float(np.median(med)) if len(med) else None,
            "noise_floor_rmse_mm": float(np.sqrt(np.mean(rms * rms))) if len(rms) else None,
            "noise_floor_n": int(len(med))}


def _block(g: pd.DataFrame, k: str, kw) -> dict:
    """Error statistics with intervals over the fruits of ``g`` (failed estimates counted, not averaged)."""
    n = len(g)
    ok = g[f"{k}.ok"].astype(bool) if n else pd.Series(dtype=bool)
    good = g[ok] if n else g
    err = good[f"{k}.err_mm"].to_numpy(float) if len(good) else np.zeros(0)
    los = good[f"{k}.los_err_mm"].to_numpy(float) if len(good) else np.zeros(0)
    ivs = bootstrap_stats(err, STATS, **kw)
    biv = bootstrap_stats(los, {"bias_mm": np.mean}, **kw)["bias_mm"]
    out = {s: iv.value for s, iv in ivs.items()}
    out["bias_mm"] = biv.value
    out["ci95"] = {s: (None if iv.lo is None else [iv.lo, iv.hi]) for s, iv in {**ivs, "bias_mm": biv}.items()}
    n_ok = int(ok.sum())
    out.update({"n": n, "n_ok": n_ok, "failure_rate": (1 - n_ok / n) if n else None})
    fl = _floor_stats(good[good["floor_ok"].astype(bool)] if len(good) else good)
    out.update(fl)
    f = fl["noise_floor_median_mm"]
    out["ratio_to_floor"] = (out["median_mm"] / f) if (out["median_mm"] is not None and f) else None
    return out


def _combo_metrics(df: pd.DataFrame, k: str, p: PositionProtocol, kw) -> dict:
    res = _block(df, k, kw)
    n = len(df)
    ok = df[f"{k}.ok"].astype(bool) if n else pd.Series(dtype=bool)
    res["failure_reasons"] = reason_counts(df.loc[~ok, f"{k}.reason"]) if n else {}
    lo, hi = p.headline_range_m
    in_range = (df["distance_m"] >= lo) & (df["distance_m"] < hi) if n else pd.Series(dtype=bool)
    res["headline"] = _block(df[in_range] if n else df, k, kw)
    res["by_distance"] = {}
    if n:
        bins = df["distance_m"].map(lambda d: distance_bin(d, p.bin_m))
        for b in sorted(set(bins)):
            res["by_distance"][bin_label(*b)] = {"lo_m": b[0], "hi_m": b[1], **_block(df[bins == b], k, kw)}
    return res


def _headline_compare(df: pd.DataFrame, combos: list[str], p: PositionProtocol, kw) -> dict:
    """Every method on the same fruits of the headline range: over the fruits all methods answered (``common``)
    and over all of them with failures counted (``with_failures``: a failure is a miss, and ranks worst)."""
    lo, hi = p.headline_range_m
    g = df[(df["distance_m"] >= lo) & (df["distance_m"] < hi)] if len(df) else df
    n = len(g)
    ok = {k: g[f"{k}.ok"].astype(bool).to_numpy() if n else np.zeros(0, bool) for k in combos}
    common = np.logical_and.reduce(list(ok.values())) if n else np.zeros(0, bool)
    out = {"n": n, "n_common": int(common.sum()), "methods": {}}
    for k in combos:
        err = g[f"{k}.err_mm"].to_numpy(float) if n else np.zeros(0)
        answered = err[ok[k]]
        ivs = bootstrap_stats(err[common], {"median_mm": np.median, "mean_mm": np.mean, "p90_mm": p90}, **kw)
        worst = np.where(ok[k], np.nan_to_num(err, nan=SENTINEL_MM), SENTINEL_MM)
        med_all = bootstrap_stats(worst, {"median_mm": np.median}, **kw)["median_mm"]
        wf = {"n": n, "failure_rate": (1 - float(ok[k].mean())) if n else None,
              "median_mm": _below(med_all.value),
              "ci95": {"median_mm": None if med_all.lo is None else [_below(med_all.lo), _below(med_all.hi)]}}
        for t in WITHIN_MM:
            iv = wilson((ok[k] & (np.nan_to_num(err, nan=np.inf) <= t)).astype(float)) if n else None
            wf[f"within_{t:g}mm"] = None if iv is None else iv.value
            wf["ci95"][f"within_{t:g}mm"] = None if iv is None else [iv.lo, iv.hi]
        absurd = float((answered > ABSURD_MM).mean()) if len(answered) else None
        out["methods"][k] = {
            "common": {**{s: iv.value for s, iv in ivs.items()}, "n": int(common.sum()),
                       "ci95": {s: (None if iv.lo is None else [iv.lo, iv.hi]) for s, iv in ivs.items()}},
            "with_failures": wf, "absurd_share": absurd,
            "max_error_mm": float(answered.max()) if len(answered) else None}
    rates = [v["with_failures"]["failure_rate"] for v in out["methods"].values()
             if v["with_failures"]["failure_rate"] is not None]
    floor = min(rates) if rates else 0.0
    for k, v in out["methods"].items():
        fr, ab = v["with_failures"]["failure_rate"], v["absurd_share"]
        why = []
        if fr is not None and fr > floor + MAX_EXTRA_FAILURE + 1e-12:
            why.append(f"fails on {100 * fr:.1f} % (the surest method {100 * floor:.1f} %)")
        if ab is not None and ab > MAX_ABSURD_SHARE:
            why.append(f"{100 * ab:.1f} % of its answers are off by more than {ABSURD_MM:g} mm")
        if v["common"]["median_mm"] is None:
            why.append("no fruit that every method answered")
        v["eligible"] = not why
        v["not_eligible_because"] = "; ".join(why) or None
    return out


def _below(x: float | None) -> float | None:
    """A with-failures statistic that landed on a failure's rank is undefined (None)."""
    return None if x is None or x >= SENTINEL_MM else x


def _best(compare: dict) -> str | None:
    """The eligible method of smallest median over the fruits every method answered (rule in the headline)."""
    cand = [(v["common"]["median_mm"], k) for k, v in compare["methods"].items() if v["eligible"]]
    return min(cand)[1] if cand else None

