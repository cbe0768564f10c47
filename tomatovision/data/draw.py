"""Draw one sample (``tomatovision dataset show``): annotated RGB beside its colour-mapped depth."""
from __future__ import annotations

import cv2
import numpy as np

from .sample import Sample

CLASS_COLOURS = {  # RGB
    "fruit": (230, 25, 75), "peduncle": (60, 220, 75), "main_stem": (255, 225, 25),
    "calyx": (245, 130, 48), "leaf": (70, 240, 240),
}
APPROACH_COLOUR = (255, 255, 255)
BLOCKED_COLOUR = (255, 0, 0)
ALPHA = 0.45


def show_frame(sample: Sample, depth_range: tuple[float, float] | None = None) -> np.ndarray:
    """RGB uint8 (H, 2W, 3): left, the image with masks (class colours), boxes, fruit ids, projected fruit
    centres and approach marks; right, the depth colour-mapped (TURBO, near = red) with invalid pixels black.

    Approach marks (docs/conventions.md): front = a ring around the centre (the end-effector comes along the
    line of sight); left / right = a horizontal arrow from that side of the fruit toward it; blocked = red X.
    """
    fr = sample.frame
    h, w = fr.rgb.shape[:2]
    img = fr.rgb.astype(np.float32)
    for inst in sample.instances:
        m = inst.mask
        img[m] = (1 - ALPHA) * img[m] + ALPHA * np.array(CLASS_COLOURS[inst.class_name], np.float32)
    img = np.ascontiguousarray(np.clip(img, 0, 255).astype(np.uint8))
    scale = max(1, round(min(h, w) / 240))  # line width and text size for big images
    for inst in sample.instances:
        x, y, bw, bh = inst.bbox
        if bw <= 0 or bh <= 0:
            continue
        col = CLASS_COLOURS[inst.class_name]
        cv2.rectangle(img, (int(x), int(y)), (int(x + bw - 1), int(y + bh - 1)), col, scale)
        if inst.class_name == "fruit" and inst.fruit_id is not None:
            cv2.putText(img, str(inst.fruit_id), (int(x), max(int(y) - 2, 8 * scale)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.3 * scale, col, max(1, scale // 2), cv2.LINE_AA)
    for lab in sample.fruits:
        _draw_label(img, fr.intrinsics, lab, scale)
    return np.concatenate([img, depth_colour(fr.depth, depth_range)], axis=1)


def _draw_label(img: np.ndarray, intr, lab, scale: int) -> None:
    c = np.asarray(lab.center, float)
    if not np.isfinite(c).all() or c[2] <= 0:
        return
    u, v = intr.project(c)
    r = max(3.0, intr.fx * float(max(lab.semi_axes)) / c[2])  # apparent radius, px
    p = (int(round(u)), int(round(v)))
    cv2.circle(img, p, 2 * scale, APPROACH_COLOUR, -1, cv2.LINE_AA)  # the 3D centre, projected
    if lab.approach == "front":
        cv2.circle(img, p, int(round(0.6 * r)), APPROACH_COLOUR, scale, cv2.LINE_AA)
    elif lab.approach in ("left", "right"):
        side = -1 if lab.approach == "left" else 1  # the side the end-effector comes from
        tail = (int(round(u + side * (r + max(8.0, r)))), p[1])
        head = (int(round(u + side * r)), p[1])
        cv2.arrowedLine(img, tail, head, APPROACH_COLOUR, scale, cv2.LINE_AA, tipLength=0.35)
    else:  # blocked
        d = int(round(0.5 * r))
        cv2.line(img, (p[0] - d, p[1] - d), (p[0] + d, p[1] + d), BLOCKED_COLOUR, scale + 1, cv2.LINE_AA)
        cv2.line(img, (p[0] - d, p[1] + d), (p[0] + d, p[1] - d), BLOCKED_COLOUR, scale + 1, cv2.LINE_AA)


def depth_colour(depth: np.ndarray, depth_range: tuple[float, float] | None = None) -> np.ndarray:
    """Depth (m, 0 = invalid) to RGB uint8 with cv2's TURBO map (near red, far blue); invalid pixels black.

    The range defaults to the 1st-99th percentile of the valid depth.
    """
    valid = np.isfinite(depth) & (depth > 0)
    out = np.zeros(depth.shape + (3,), np.uint8)
    if not valid.any():
        return out
    lo, hi = depth_range if depth_range else np.percentile(depth[valid], [1, 99])
    t = np.clip((np.where(valid, depth, lo) - lo) / max(hi - lo, 1e-6), 0, 1)
    grey = np.rint(255 * (1 - t)).astype(np.uint8)  # near -> 255 -> red end of TURBO
    rgb = cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    out[valid] = rgb[valid]
    return out
