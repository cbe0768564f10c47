"""Confusion matrix of classes (plus ``background``) at an operating threshold: each ground truth is paired
with the unused prediction of any class of highest IoU >= the threshold; unpaired ground truth count as
predicted ``background``, unpaired predictions as ``background`` ground truth."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..matching import iou_matrix

BACKGROUND = "background"


def confusion_matrix(pairs, classes: list[str], iou_type: str = "bbox", iou_thr: float = 0.5,
                     threshold: float = 0.5) -> dict:
    """``pairs``: iterable of (ground truth list, prediction list) per image, as for ``match_image``.
    Returns ``{labels, matrix}`` with ``matrix[i][j]`` = count of ground truth ``labels[i]`` predicted as
    ``labels[j]`` (the last label is ``background``)."""
    labels = list(classes) + [BACKGROUND]
    idx = {c: k for k, c in enumerate(labels)}
    mat = np.zeros((len(labels), len(labels)), int)
    for gts, dts in pairs:
        g = [x for x in gts if x["class_name"] in idx and not (x.get("iscrowd") or x.get("ignore"))]
        ign = [x for x in gts if x["class_name"] in idx and (x.get("iscrowd") or x.get("ignore"))]
        d = sorted((x for x in dts if x["class_name"] in idx and x["score"] >= threshold), key=lambda x: -x["score"])
        iou = iou_matrix(d, g, iou_type)
        used_d, used_g = set(), set()
        for flat in np.argsort(-iou, axis=None, kind="stable") if iou.size else []:
            i, j = divmod(int(flat), len(g))
            if iou[i, j] < iou_thr:
                break
            if i in used_d or j in used_g:
                continue
            used_d.add(i)
            used_g.add(j)
            mat[idx[g[j]["class_name"]], idx[d[i]["class_name"]]] += 1
        for j, x in enumerate(g):
            if j not in used_g:
                mat[idx[x["class_name"]], idx[BACKGROUND]] += 1
        iou_ign = iou_matrix(d, ign, iou_type, [True] * len(ign))
        for i, x in enumerate(d):
            if i not in used_d and not (iou_ign.shape[1] and iou_ign[i].max() >= iou_thr):
                mat[idx[BACKGROUND], idx[x["class_name"]]] += 1
    return {"labels": labels, "matrix": mat.tolist(), "threshold": threshold, "iou_thr": iou_thr}


def plot_confusion(cm: dict, path, title: str = "") -> Path:
    """The confusion matrix (``confusion_matrix`` output) as a PNG: counts; rows ground truth, columns prediction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels, mat = cm["labels"], np.asarray(cm["matrix"], int)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(labels) + 2), 1.0 * len(labels) + 1.8), dpi=100)
    rows = mat.sum(1, keepdims=True)
    ax.imshow(np.where(rows > 0, mat / np.maximum(rows, 1), 0.0), cmap="Blues", vmin=0, vmax=1)
    for i in range(len(labels)):
        for j in range(len(labels)):
            ax.text(j, i, str(mat[i, j]), ha="center", va="center", fontsize=8,
                    color="white" if rows[i, 0] and mat[i, j] / rows[i, 0] > 0.6 else "black")
    ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    ax.set(xlabel="prediction", ylabel="ground truth")
    ax.set_title(title or "confusion matrix (colour: row share)", fontsize=8, wrap=True)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
