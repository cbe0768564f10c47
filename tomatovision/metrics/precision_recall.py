"""Precision and recall at an operating score threshold, and precision-recall curves (soft-gripper paper:
precision = TP / (TP + FP), recall = TP / (TP + FN), a hit being IoU >= 0.5 with an unmatched ground truth)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..matching import Matches


def _ratio(a: int, b: int) -> float | None:
    return None if b == 0 else round(a / b, 6)


def precision_recall(m: Matches, threshold: float, cls: str | None = None) -> dict:
    """``precision, recall, f1, tp, fp, fn`` of the predictions scoring >= ``threshold`` (one class or all);
    a ratio with a zero denominator is None."""
    ds = np.asarray(m.dt_score, float)
    hit = np.asarray(m.dt_hit, bool)
    keep = ds >= threshold
    gs = [s for s, c in zip(m.gt_score, m.gt_class) if cls is None or c == cls]
    if cls is not None:
        keep &= np.asarray([c == cls for c in m.dt_class], bool) if len(ds) else keep
    tp = int((keep & hit).sum())
    fp = int((keep & ~hit).sum())
    n_gt = len(gs)
    tp_gt = sum(1 for s in gs if s is not None and s >= threshold)
    assert tp_gt == tp, "matching bookkeeping differs"
    p, r = _ratio(tp, tp + fp), _ratio(tp, n_gt)
    f1 = None if p is None or r is None or p + r == 0 else round(2 * p * r / (p + r), 6)
    return {"threshold": threshold, "precision": p, "recall": r, "f1": f1, "tp": tp, "fp": fp,
            "fn": n_gt - tp, "n_gt": n_gt}


def recall_by_attribute(m: Matches, threshold: float, key: str, cls: str = "fruit") -> dict:
    """Recall per value of a ground-truth attribute (e.g. ``ripeness``) at ``threshold``."""
    groups: dict[str, list] = {}
    for c, s, a in zip(m.gt_class, m.gt_score, m.gt_attrs):
        if c == cls and key in a:
            groups.setdefault(str(a[key]), []).append(s is not None and s >= threshold)
    return {v: {"recall": round(float(np.mean(h)), 6), "n_gt": len(h)} for v, h in sorted(groups.items())}


def pr_curve(m: Matches, cls: str | None = None) -> dict:
    """Precision and recall at every distinct score (descending), as lists ``score, precision, recall``."""
    sel = [i for i, c in enumerate(m.dt_class) if cls is None or c == cls]
    n_gt = sum(1 for c in m.gt_class if cls is None or c == cls)
    s = np.asarray([m.dt_score[i] for i in sel], float)
    h = np.asarray([m.dt_hit[i] for i in sel], bool)
    order = np.argsort(-s, kind="stable")
    s, h = s[order], h[order]
    tp, fp = np.cumsum(h), np.cumsum(~h)
    last = np.r_[s[1:] != s[:-1], True] if len(s) else np.zeros(0, bool)  # the end of each score tie
    prec = tp / np.maximum(tp + fp, 1)
    rec = tp / n_gt if n_gt else np.zeros_like(prec, dtype=float)
    return {"score": s[last].round(6).tolist(), "precision": prec[last].round(6).tolist(),
            "recall": np.asarray(rec)[last].round(6).tolist(), "n_gt": n_gt}


def curve_threshold(curve: dict, target: float) -> float | None:
    """On a ``pr_curve`` dict, the lowest score threshold whose precision is >= ``target`` (recall only grows
    as the threshold falls, so this is the most recall at that precision); None when no threshold reaches it."""
    ok = [s for s, p in zip(curve["score"], curve["precision"]) if p >= target]
    return min(ok) if ok else None


def threshold_for_precision(m: Matches, target: float, cls: str | None = None) -> float | None:
    """The lowest score threshold whose precision is >= ``target`` (the most recall at that precision)."""
    return curve_threshold(pr_curve(m, cls), target)


def plot_pr(curves: dict[str, dict], path: str | Path, title: str = "", marks: dict | None = None) -> Path:
    """Save PR curves (name -> ``pr_curve`` dict) as a PNG; ``marks`` (name -> (recall, precision)) are dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4), dpi=100)
    for name, c in curves.items():
        ax.plot([0.0] + c["recall"], [1.0] + c["precision"], label=f"{name} (n_gt={c['n_gt']})")
    for name, (r, p) in (marks or {}).items():
        if r is not None and p is not None:
            ax.plot([r], [p], "o", label=name)
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1.01), ylim=(0, 1.01), title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def confidence_curves(curve: dict) -> dict:
    """Precision, recall and F1 against the score threshold (ultralytics' P / R / F1-confidence curves) from a
    :func:`pr_curve`: at threshold t every detection scoring >= t is kept. Also the threshold of best F1."""
    s = np.asarray(curve["score"], float)
    p = np.asarray(curve["precision"], float)
    r = np.asarray(curve["recall"], float)
    f1 = np.where(p + r > 0, 2 * p * r / np.maximum(p + r, 1e-12), 0.0)
    k = int(np.argmax(f1)) if len(f1) else None
    return {"score": s.tolist(), "precision": p.tolist(), "recall": r.tolist(), "f1": f1.round(6).tolist(),
            "best_f1": None if k is None else float(f1[k]), "best_f1_threshold": None if k is None else float(s[k])}


def plot_confidence(curves: dict[str, dict], path: str | Path, title: str = "",
                    threshold: float | None = None) -> Path:
    """P, R and F1 against the score threshold, one panel each, one line per class (name -> ``pr_curve``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), dpi=100)
    for name, c in curves.items():
        cc = confidence_curves(c)
        for ax, key in zip(axes, ("precision", "recall", "f1")):
            label = name if key != "f1" or cc["best_f1"] is None else \
                f"{name}: best {cc['best_f1']:.2f} at {cc['best_f1_threshold']:.2f}"
            ax.plot(cc["score"], cc[key], label=label)
    for ax, key in zip(axes, ("precision", "recall", "F1")):
        if threshold is not None:
            ax.axvline(threshold, color="k", ls=":", lw=1, label=f"operating threshold {threshold:g}")
        ax.set(xlabel="score threshold", ylabel=key, xlim=(0, 1.0), ylim=(0, 1.01), title=f"{key}-confidence")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
