"""What the review page shows of each frame: its fruits, their labels, and (with predictions) matches and errors.

Matching follows ``tomatovision.matching``: per class the file predicts, predictions scoring at least
the operating threshold are taken in decreasing score order and each is matched to the unmatched ground-truth
instance of highest mask IoU if that IoU is >= 0.5. A ground-truth instance of a predicted class left unmatched is
a miss; a prediction left unmatched is a false positive. Classes the file never predicts are not scored.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..data.draw import ALPHA, CLASS_COLOURS, depth_colour, show_frame
from ..matching import IOU_THRESHOLD, greedy_match, mask_iou
from ..instances import Instance, decode_mask

MATCHED_COLOUR = (40, 210, 60)  # RGB
FALSE_POSITIVE_COLOUR = (255, 170, 0)
MISSED_COLOUR = (255, 0, 255)
LAYERS = ("gt", "pred", "plain")


@dataclass
class FrameMatch:
    """Matches of one frame: gt annotation id -> (prediction index, IoU, score); misses; false positives."""

    predictions: list[Instance] = field(default_factory=list)  # above the threshold
    matched: dict[int, tuple[int, float, float]] = field(default_factory=dict)
    missed: list[int] = field(default_factory=list)  # gt annotation ids
    false_positives: list[int] = field(default_factory=list)  # indices into predictions


def gt_instance(a: dict, cat_names: dict[int, str]) -> Instance:
    """A loader-validated annotation (it carries ``_rle``) as an Instance."""
    return Instance(cat_names[a["category_id"]], a["_rle"], tuple(a["bbox"]), a.get("score"), a.get("fruit_id"),
                    a["id"], a.get("attributes", {}))


def match_frame(anns: list[dict], cat_names: dict[int, str], instances, classes, score_threshold: float) -> FrameMatch:
    """Match one image's predicted instances (of a file or a model predicting ``classes``) to its ground truth
    (module doc)."""
    preds = [p for p in instances if (1.0 if p.score is None else p.score) >= score_threshold]
    out = FrameMatch(preds)
    scored = set(classes)
    for cls in scored:
        gt = [a for a in anns if cat_names[a["category_id"]] == cls]
        pi = [i for i, p in enumerate(preds) if p.class_name == cls]
        gi = [gt_instance(a, cat_names) for a in gt]
        pairs = greedy_match(mask_iou([preds[i] for i in pi], gi), [preds[i].score for i in pi], IOU_THRESHOLD)
        hit_p, hit_g = set(), set()
        for i, j, iou in pairs:
            out.matched[gt[j]["id"]] = (pi[i], iou, float(preds[pi[i]].score))
            hit_p.add(pi[i])
            hit_g.add(j)
        out.missed += [gt[j]["id"] for j in range(len(gt)) if j not in hit_g]
        out.false_positives += [i for i in pi if i not in hit_p]
    out.false_positives.sort()
    return out


def _png(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _scale(h: int, w: int) -> int:
    return max(1, round(min(h, w) / 240))


def render_gt(sample) -> np.ndarray:
    """The annotated RGB of ``tomatovision dataset show`` (masks, boxes, fruit ids, centres, approach marks)."""
    w = sample.frame.rgb.shape[1]
    return np.ascontiguousarray(show_frame(sample)[:, :w])


def render_predictions(sample, gt_anns: list[dict], cat_names: dict[int, str], m: FrameMatch) -> np.ndarray:
    """RGB with the matched predictions (green), false positives (amber) and missed ground truth (magenta):
    masks tinted, boxes drawn, scores and IoUs written beside them."""
    rgb = sample.frame.rgb
    h, w = rgb.shape[:2]
    s = _scale(h, w)
    img = rgb.astype(np.float32)
    by_id = {a["id"]: a for a in gt_anns}
    items = []  # (mask rle, bbox, colour, text)
    for gid, (pi, iou, score) in m.matched.items():
        p = m.predictions[pi]
        items.append((p.rle, p.bbox, MATCHED_COLOUR, f"{score:.2f} IoU {iou:.2f}"))
    for gid in m.missed:
        a = by_id[gid]
        items.append((a["_rle"], a["bbox"], MISSED_COLOUR, "miss"))
    for pi in m.false_positives:
        p = m.predictions[pi]
        items.append((p.rle, p.bbox, FALSE_POSITIVE_COLOUR, f"FP {p.score:.2f}"))
    for rle, _, col, _ in items:
        mk = decode_mask(rle)
        img[mk] = (1 - ALPHA) * img[mk] + ALPHA * np.array(col, np.float32)
    img = np.ascontiguousarray(np.clip(img, 0, 255).astype(np.uint8))
    for rle, (x, y, bw, bh), col, text in items:
        if bw <= 0 or bh <= 0:
            continue
        cv2.rectangle(img, (int(x), int(y)), (int(x + bw - 1), int(y + bh - 1)), col, s)
        cv2.putText(img, text, (int(x), max(int(y) - 2, 8 * s)), cv2.FONT_HERSHEY_SIMPLEX, 0.3 * s, col,
                    max(1, s // 2), cv2.LINE_AA)
    return img


def depth_range(sample) -> tuple[float, float] | None:
    """(near, far) metres of the depth colour map (1st / 99th percentile of the valid depth); None: no depth."""
    d = sample.frame.depth
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        return None
    lo, hi = np.percentile(d[valid], [1, 99])
    return float(lo), float(hi)


def render_depth(sample) -> np.ndarray:
    return depth_colour(sample.frame.depth, depth_range(sample))


def colour_bar(width: int = 256, height: int = 12) -> np.ndarray:
    """The depth colour map from near (left) to far (right), as ``render_depth`` draws it."""
    ramp = np.tile(np.linspace(1.0, 2.0, width, dtype=np.float32), (height, 1))
    return depth_colour(ramp, (1.0, 2.0))


def depth_mm(sample) -> bytes:
    """The frame's depth as little-endian uint16 millimetres, row-major (0: no reading), for the cursor readout."""
    d = np.nan_to_num(sample.frame.depth, nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(np.rint(d * 1000.0), 0, 65535).astype("<u2").tobytes()


__all__ = ["CLASS_COLOURS", "FALSE_POSITIVE_COLOUR", "FrameMatch", "LAYERS", "MATCHED_COLOUR", "MISSED_COLOUR",
           "colour_bar", "depth_mm", "depth_range", "match_frame", "render_depth", "render_gt", "render_predictions"]
