"""Approach-direction evaluation: the ellipse rule (paper), ellipse-depth and sweep-3d (ours) against the sweep labels.

Scored: fruits with visible_fraction >= 0.5 labelled left / front / right (:mod:`.protocol`); "blocked" fruits
are run too and reported apart (what the estimator would do where no direction is free). Accuracy per
peduncle category I / II / III, their mean (the paper's "Ave.", Table 2 of approach-direction-ellipse-yolov8.txt)
and the overall accuracy, each with a seeded bootstrap 95 % interval. A failed estimate (ok=False, or no
matching predicted mask) counts as a wrong answer and in ``failure_rate``.
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from .. import sweep
from ..data.errors import DatasetError
from ..data.schema import ANNOTATIONS
from ..estimators.approach import classify_approach
from ..labels import CATEGORIES
from . import paper
from .base import EvaluationResult, Evaluator, WorstK, fruit_ids, reason_counts
from .bootstrap import N_RESAMPLES, bootstrap_ci, mean_of_groups_ci
from .crop import fruit_crop
from .protocol import DIRECTIONS, ApproachProtocol, Exclusions, bin_label, distance_bin

METHODS = ("ellipse", "ellipse-depth", "sweep-3d")
# run by default: ellipse-depth equals ellipse on ground-truth masks (docs/evaluation.md), so it is asked for by
# name (--methods ellipse-depth), for predicted masks whose peduncles leak over the fruit
DEFAULT_METHODS = ("ellipse", "sweep-3d")
PRIMARY_ORDER = ("sweep-3d", "ellipse-depth", "ellipse")  # the headline: our best method that was run
SWEEP_OBSTACLES = ("peduncle", "main_stem")  # sweep-3d back-projects every stem pixel


def _sweep_api():
    """(classify_approach_sweep, observe_stems), looked up at call time (so a test can swap the estimator)."""
    from ..estimators import approach_sweep

    return approach_sweep.classify_approach_sweep, approach_sweep.observe_stems


def available_methods() -> tuple[str, ...]:
    """The approach methods an evaluator can run."""
    return METHODS


PRED_LABELS = DIRECTIONS + ("unknown",)


class ApproachEvaluation(EvaluationResult):
    """Result of :class:`ApproachEvaluator`; ``blocked`` holds the blocked fruits (not in ``per_fruit``)."""

    task = "approach"

    @property
    def blocked(self) -> pd.DataFrame:
        return self.extra_tables.get("blocked", pd.DataFrame())

    @property
    def methods(self) -> dict[str, dict]:
        """method -> {accuracy: {I, II, III, mean, overall}, ci95, n, ...}."""
        return self.metrics.get("methods", {})

    @property
    def primary(self) -> str | None:
        """The method the targets are stated for (sweep-3d when run)."""
        return self.metrics.get("primary")

    @property
    def n_blocked(self) -> int | None:
        return (self.metrics.get("protocol") or {}).get("n_blocked")

    def plot(self, out_dir) -> list[Path]:
        from . import plots

        return plots.approach_plots(self, Path(out_dir))


class ApproachEvaluator(Evaluator):
    """Runs each approach method on every scored fruit of each frame (one crop, masks decoded once)."""

    task = "approach"

    def __init__(self, methods=None, *, protocol: ApproachProtocol | None = None, estimator_kwargs=None,
                 obstacle_classes=("peduncle",), n_resamples: int = N_RESAMPLES, seed: int = 0, gallery_k: int = 12,
                 label_protocol: dict | None = None, sweep_kwargs=None):
        methods = DEFAULT_METHODS if methods is None else tuple(methods)
        bad = [m for m in methods if m not in available_methods()]
        if bad or not methods:
            raise ValueError(f"approach methods must be among {available_methods()}, got {methods}")
        self.methods = tuple(methods)
        self.protocol = protocol or ApproachProtocol()
        self.estimator_kwargs = dict(estimator_kwargs or {})
        self.sweep_kwargs = dict(sweep_kwargs or {})
        # the approach label's end-effector radius and sweep length; None: the dataset's info.label_protocol
        self.label_protocol = None if label_protocol is None else sweep.protocol(**label_protocol)
        self.obstacle_classes = tuple(obstacle_classes)  # the "peduncle" mask given to the rule (paper: peduncle)
        self.n_resamples, self.seed, self.gallery_k = int(n_resamples), int(seed), int(gallery_k)
        super().__init__()

    def reset(self) -> None:
        self._reset_common()
        self.rows: list[dict] = []
        self.blocked_rows: list[dict] = []
        self.exclusions = Exclusions()
        self.worst = {m: WorstK(self.gallery_k) for m in self.methods}
        self.counts = Counter()  # frames with peduncle instances, labelled fruits seen

    def run_protocol(self) -> dict:
        """The label protocol sweep-3d uses: the one given, else the dataset's (the runner's context:
        ``sweep.protocol_of(info)``), else the defaults (samples given to process() directly)."""
        if self.label_protocol is not None:
            return self.label_protocol
        return self.context.get("label_protocol") or sweep.protocol()

    def _check_classes(self) -> None:
        """A dataset that declares no peduncle class cannot be scored: the rule's input does not exist."""
        names = self.context.get("dataset_classes")
        if names is not None and "peduncle" not in names:
            raise DatasetError(self._annotations(), "categories", "evaluate approach needs the class 'peduncle' "
                               f"(the approach rules' input); the dataset's classes are {sorted(names)}")

    def _annotations(self):
        root = self.context.get("dataset_path")
        return Path(root) / ANNOTATIONS if root else Path("<samples given to process()>")

    def _classify(self, frame, crop, fm, ped_full, method, stem_points=None, placed=None):
        if method == "sweep-3d":  # 3-D: the crop with shifted intrinsics gives the same centre and gaps
            classify, _ = _sweep_api()
            prot = self.run_protocol()
            return classify(crop.cut(fm.mask), None, crop.depth, crop.intrinsics, points=stem_points(),
                            radius=prot["ee_radius_m"], length=prot["sweep_length_m"],
                            placed=placed(fm.fruit_id, crop, fm) if placed else None, **self.sweep_kwargs)
        kw = dict(depth=crop.depth, intrinsics=crop.intrinsics, method=method, **self.estimator_kwargs)
        r = classify_approach(crop.cut(fm.mask), crop.cut(ped_full), **kw)
        if r.e_out is not None:
            (cx, cy), (w, h), _ = r.e_out
            rad = 0.5 * max(w, h) + 1
            u, v = cx + crop.x0, cy + crop.y0
            if not crop.contains_window(u - rad, v - rad, u + rad, v + rad, frame.depth.shape):
                # E_out reaches past the crop: run on the full frame (exactly what the estimator would see)
                kw.update(depth=frame.depth, intrinsics=frame.intrinsics)
                r = classify_approach(fm.mask, ped_full, **kw)
                r.extra["full_frame"] = True
        return r

    def process(self, sample, predictions=None) -> None:
        fms = self._begin_frame(sample, predictions)
        frame = sample.frame
        cache = {}

        def placed(fid, crop, fm):  # each fruit placed once per frame (the continuation and sweep-3d share it)
            if ("placed", fid) not in cache:
                from ..estimators.approach_sweep import place_fruit

                cache[("placed", fid)] = place_fruit(crop.cut(fm.mask), crop.depth, crop.intrinsics)
            return cache[("placed", fid)]

        def stem_points():  # the stem pixels with their cleaned depth, once per frame (sweep-3d)
            if "pts" not in cache:
                noise = float(self.context.get("noise_scale", 1.0))
                obs = _sweep_api()[1](fms.class_mask(SWEEP_OBSTACLES), frame.depth, frame.intrinsics,
                                      noise_scale=noise)
                cache["pts"] = _continue_peduncles(obs, sample, fms, noise, placed)
            return cache["pts"]

        if self.n_frames == 1:
            self._check_classes()
        self.counts["frames"] += 1
        self.counts["frames_with_peduncle"] += int(bool(sample.instances.of_class("peduncle")))  # ground truth
        self.counts["fruits_labelled"] += len(sample.fruits)
        for lab in sample.fruits:
            if not self.exclusions.check(self.protocol.rules(lab)):
                continue
            fm = fms.fruit(lab.fruit_id)
            row = fruit_ids(sample, lab, fm)
            row["label"] = lab.approach
            crop = fruit_crop(frame, fm.bbox) if fm.matched else None
            obstacles = fms.class_mask(self.obstacle_classes)
            for m in self.methods:
                if crop is None:
                    row.update({f"{m}.pred": "unknown", f"{m}.ok": False, f"{m}.correct": False,
                                f"{m}.rule": "none", f"{m}.reason": "no predicted fruit matched (IoU >= 0.5)"})
                    res = None
                else:
                    res = self._classify(frame, crop, fm, obstacles, m, stem_points, placed)
                    row.update({f"{m}.pred": res.label, f"{m}.ok": bool(res.ok),
                                f"{m}.correct": bool(res.ok and res.label == lab.approach), f"{m}.rule": res.rule,
                                f"{m}.reason": res.reason, f"{m}.n_in": res.n_in, f"{m}.n_left": res.n_left,
                                f"{m}.n_right": res.n_right, f"{m}.n_behind": res.n_behind})
                    for k, g in (res.extra.get("gaps_m") or {}).items():  # sweep-3d: free gap per direction
                        row[f"{m}.gap_{k}_m"] = g
                if lab.approach != "blocked" and not row[f"{m}.correct"]:
                    bad = (2.0 if not row[f"{m}.ok"] else 1.0) + lab.visible_fraction
                    obst = fms.class_mask(SWEEP_OBSTACLES) if m == "sweep-3d" else obstacles
                    self.worst[m].offer(bad, lambda res=res, m=m, obst=obst: _gallery_item(
                        sample, lab, fm, crop, res, obst, row[f"{m}.pred"]))
            (self.blocked_rows if lab.approach == "blocked" else self.rows).append(row)

    def _check_scored(self) -> None:
        """Nothing to score is an input error, not "0 of 0 fruits": say which file and what is missing."""
        path = self._annotations()
        if self.counts["frames"] and not self.counts["fruits_labelled"]:
            raise DatasetError(path, "annotations[].fruit_3d", f"none of the {self.counts['frames']} frames has "
                               "a fruit with a 3D label (fruit_3d with approach and category); evaluate approach "
                               "scores against those labels")
        if self.counts["frames"] and not self.counts["frames_with_peduncle"]:
            raise DatasetError(path, "annotations[].category_id", f"none of the {self.counts['frames']} frames has "
                               "a ground-truth peduncle instance; the approach rules need the peduncle class")
        if self.counts["fruits_labelled"] and not self.rows:
            n_blocked = len(self.blocked_rows)
            raise DatasetError(path, "annotations[].fruit_3d.approach", f"no fruit has an approach label left / "
                               f"front / right with visible_fraction >= {self.protocol.min_visible:g} "
                               f"({self.counts['fruits_labelled']} labelled fruits: {n_blocked} blocked, "
                               f"{self.exclusions.to_dict().get('n_excluded', 'the rest')} excluded)")

    def result(self) -> ApproachEvaluation:
        self._check_scored()
        df = pd.DataFrame(self.rows)
        blocked = pd.DataFrame(self.blocked_rows)
        kw = dict(n_resamples=self.n_resamples, seed=self.seed)
        methods = {m: _method_metrics(df, blocked, m, kw) for m in self.methods}
        primary = next(m for m in PRIMARY_ORDER if m in methods)
        head = self._header(self.n_resamples, self.seed)
        prot = {**self.exclusions.to_dict(), "n_scored": len(df), "n_blocked": len(blocked),
                "rules": {"min_visible_fraction": self.protocol.min_visible, "labels": list(DIRECTIONS)},
                "obstacle_classes": list(self.obstacle_classes),
                "label_protocol": self.run_protocol() if "sweep-3d" in self.methods else None}
        pm = methods[primary]
        metrics = {**head, "protocol": prot, "primary": primary,
                   "accuracy": pm["accuracy"], "ci95": pm["ci95"], "n": pm["n"], "confusion": pm["confusion"],
                   "failure_rate": pm["failure_rate"], "methods": methods, "paper": paper.APPROACH}
        return ApproachEvaluation(df, metrics, {m: w.items() for m, w in self.worst.items()},
                                  {"blocked": blocked})


def _continue_peduncles(obs, sample, fms, noise_scale: float, placed):
    """sweep-3d's stems plus each peduncle's part hidden behind a fruit of the frame (every labelled fruit with
    a mask from the mask source, placed on its crop as sweep-3d places it): ``approach_sweep.continue_behind``."""
    from ..estimators import approach_sweep

    frame, fruits = sample.frame, []
    ped = fms.class_mask(("peduncle",))
    h, w = ped.shape
    ring = 4 + 1  # continue_behind's ring_px, and a pixel of rounding
    for lab in sample.fruits:
        fm = fms.fruit(lab.fruit_id)
        if not fm.matched:
            continue
        x, y, bw, bh = (int(round(b)) for b in fm.bbox)
        if not ped[max(0, y - ring):min(h, y + bh + ring), max(0, x - ring):min(w, x + bw + ring)].any():
            continue  # no peduncle near it: nothing to continue
        crop = fruit_crop(frame, fm.bbox)
        est = placed(lab.fruit_id, crop, fm)[0]
        if est is not None:
            fruits.append((crop.cut(fm.mask), est[0], est[1], (crop.x0, crop.y0)))
    return approach_sweep.continue_behind(obs, ped, fruits, frame.depth, frame.intrinsics, noise_scale=noise_scale)


def _gallery_item(sample, lab, fm, crop, res, obstacles, pred) -> dict:
    """A small record to draw later: the crop's RGB, masks and ellipses (crop coordinates)."""
    item = {"image_id": sample.image_id, "fruit_id": lab.fruit_id, "label": lab.approach, "pred": pred,
            "category": lab.category, "rule": getattr(res, "rule", "none"), "rgb": None}
    if crop is None:
        return item
    item.update(rgb=crop.frame.rgb.copy(), mask=crop.cut(fm.mask).copy(), peduncle=crop.cut(obstacles).copy())
    if res is not None and res.e_base is not None:
        dx, dy = (-crop.x0, -crop.y0) if res.extra.get("full_frame") else (0, 0)
        item["ellipses"] = [((e[0][0] + dx, e[0][1] + dy), e[1], e[2]) for e in (res.e_base, res.e_in, res.e_out)]
        item["n_in"], item["n_left"], item["n_right"] = res.n_in, res.n_left, res.n_right
    return item


def _acc(x: pd.Series | np.ndarray, kw) -> tuple[float | None, list | None, int]:
    iv = bootstrap_ci(np.asarray(x, float), np.mean, **kw)
    return iv.value, (None if iv.lo is None else [iv.lo, iv.hi]), iv.n


def _method_metrics(df: pd.DataFrame, blocked: pd.DataFrame, m: str, kw) -> dict:
    acc, ci, n, n_correct = {}, {}, {}, {}
    correct = df[f"{m}.correct"].astype(float) if len(df) else pd.Series(dtype=float)
    groups = []
    for c in CATEGORIES:
        x = correct[df["category"] == c] if len(df) else correct
        groups.append(x.to_numpy())
        acc[c], ci[c], n[c] = _acc(x, kw)
        n_correct[c] = int(x.sum())
    mean = mean_of_groups_ci(groups, **kw)
    acc["mean"], ci["mean"], n["mean"] = mean.value, (None if mean.lo is None else [mean.lo, mean.hi]), mean.n
    acc["overall"], ci["overall"], n["overall"] = _acc(correct, kw)
    n_correct["overall"] = int(correct.sum())
    ok = df[f"{m}.ok"].astype(bool) if len(df) else pd.Series(dtype=bool)
    n_failed = int((~ok).sum())
    matrix = [[int(((df["label"] == t) & (df[f"{m}.pred"] == p)).sum()) if len(df) else 0 for p in PRED_LABELS]
              for t in DIRECTIONS]
    by_rule = {}
    if len(df):
        for rule, g in df.groupby(f"{m}.rule", sort=True):
            by_rule[str(rule)] = {"n": len(g), "accuracy": float(g[f"{m}.correct"].mean())}
    by_dist = {}
    if len(df):
        bins = df["distance_m"].map(lambda d: distance_bin(d))
        for b in sorted(set(bins)):
            a, lohi, nb = _acc(correct[bins == b], kw)
            by_dist[bin_label(*b)] = {"lo_m": b[0], "hi_m": b[1], "n": nb, "accuracy": a, "ci95": lohi}
    reasons = reason_counts(df.loc[~ok, f"{m}.reason"]) if n_failed else {}
    bpred = Counter(blocked[f"{m}.pred"]) if len(blocked) else Counter()
    return {"accuracy": acc, "ci95": ci, "n": n, "n_correct": n_correct,
            "failure_rate": (n_failed / len(df)) if len(df) else None, "n_failed": n_failed,
            "failure_reasons": reasons,
            "confusion": {"rows_truth": list(DIRECTIONS), "cols_pred": list(PRED_LABELS), "matrix": matrix},
            "by_rule": by_rule, "by_distance": by_dist,
            "blocked_predicted": {p: int(bpred.get(p, 0)) for p in PRED_LABELS}}
