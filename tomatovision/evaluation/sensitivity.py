"""How the approach figures depend on the label protocol (docs/evaluation.md "The label protocol").

For each end-effector radius, every fruit of a generated dataset is relabelled from its scene's true geometry
(:mod:`tomatovision.synth.relabel`: exact, not estimated) and the approach methods are scored against those
labels, sweep-3d running with the same radius (the robot's gripper is the one the labels are made for).
"""
from __future__ import annotations

import dataclasses
from collections import Counter

from .. import sweep
from .approach import ApproachEvaluator
from ..engine.frames import open_run_dataset, run
from ..engine.options import EngineOptions

RADII_M = (0.020, 0.030, 0.040, 0.050)


class RelabelledApproachEvaluator(ApproachEvaluator):
    """An ApproachEvaluator whose labels are remade under ``label_protocol`` before each frame is scored."""

    def __init__(self, methods=None, *, info: dict, label_protocol: dict, **kw):
        super().__init__(methods, label_protocol=label_protocol, **kw)
        self.info = dict(info)

    def process(self, sample, predictions=None) -> None:
        from ..synth.relabel import approach_labels

        new = approach_labels(self.info, sample.image_id, [f.fruit_id for f in sample.fruits], self.label_protocol)
        fruits = [dataclasses.replace(f, approach=new[f.fruit_id]) for f in sample.fruits]
        super().process(dataclasses.replace(sample, fruits=fruits), predictions)



def label_protocol_sensitivity(data, *, split: str | None = "val", radii=RADII_M, methods=("ellipse", "sweep-3d"),
                               sweep_length_m: float = sweep.SWEEP_LENGTH_M, n_resamples: int = 1000,
                               seed: int = 0, workers: int = 1, limit: int | None = None) -> list[dict]:
    """One row per radius: the label mix of the scored-visible fruits and each method's accuracy (mean of
    I / II / III with its interval, and per category)."""
    opened = open_run_dataset(data)  # once: every radius scores the same frames
    opened.split(split)  # a split the dataset lacks fails here, before any work
    info = opened.whole.doc.get("info", {})
    rows = []
    for r in radii:
        prot = sweep.protocol(r, sweep_length_m)
        ev = RelabelledApproachEvaluator(methods, info=info, label_protocol=prot, n_resamples=n_resamples, seed=seed)
        (res,) = run([ev], opened, split=split, options=EngineOptions(workers=workers), limit=limit)
        m = res.metrics
        row = {"ee_radius_m": r, "n_scored": m["protocol"]["n_scored"], "n_blocked": m["protocol"]["n_blocked"],
               "label_mix": _mix(res), "methods": {}}
        for name, mm in m["methods"].items():
            row["methods"][name] = {"mean": mm["accuracy"]["mean"], "ci95": mm["ci95"]["mean"],
                                    **{c: mm["accuracy"][c] for c in ("I", "II", "III")}}
        rows.append(row)
    return rows


def _mix(res) -> dict:
    """The label mix of the visible fruits: the scored ones (left / front / right) and the blocked ones."""
    mix = Counter(res.per_fruit["label"]) if len(res.per_fruit) else Counter()
    mix["blocked"] += len(res.blocked)
    return dict(mix)


def format_sensitivity(rows: list[dict]) -> str:
    """A markdown table: radius, label mix (share of left / front / right / blocked), each method's accuracy."""
    names = list(rows[0]["methods"]) if rows else []
    head = ["radius mm", "n", "left", "front", "right", "blocked"] + [f"{n} mean [95 % CI]" for n in names]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        mix = r["label_mix"]
        tot = sum(mix.values()) or 1
        cells = [f"{1000 * r['ee_radius_m']:.0f}", str(tot)] + [f"{mix.get(k, 0) / tot:.2f}" for k in
                                                                ("left", "front", "right", "blocked")]
        for n in names:
            v = r["methods"][n]
            ci = v["ci95"]
            iv = f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else ""
            cells.append("-" if v["mean"] is None else f"{v['mean']:.3f}{iv}")
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)
