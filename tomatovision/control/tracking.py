"""What makes a model in the loop affordable in render mode: a region of interest around the target, the
target's mask carried between detector runs by the camera's own motion, model objects kept per process, and
torch on one thread.

* **Region of interest** (:func:`roi_around`): the render and the model see only a window around where the
  target is expected -- its last box moved by the camera's motion, grown by ``ROI_MARGIN`` of its size on
  every side and at least ``ROI_MIN_PX`` wide, so that the detector has the fruit, its calyx and peduncle and
  the leaves and fruits around it as context (a cherry of 25 x 35 px at the operation position gets a
  160 x 160 px window; Faster R-CNN's anchors are 16-256 px). The window is fed to a torchvision detector at
  the full frame's scale (:func:`detector_scale`), so fruits keep the pixel size the detector was trained on.
* **Tracking between detections** (:func:`ego_homography`, :func:`warp_mask`): the robot knows how its camera
  moved between two frames; the last detected mask is warped by the homography of the plane through the
  target's estimated centre, facing the camera (the fruit is small against its distance: for a 12 mm cherry
  at 0.37 m the plane's depth error moves its pixels by well under a pixel per frame). The estimators then
  measure that mask on the current frame's depth.
"""
from __future__ import annotations

import contextlib
import math

import numpy as np

ROI_MARGIN = 1.0  # window side = box side x (1 + 2 margin)
ROI_MIN_PX = 160
ROI_ALIGN = 16  # window sides are multiples of this (the detector's stride; fewer distinct input shapes)

_MODELS: dict = {}


def cached_model(name: str):
    """``tomatovision.models.get(name)``, loaded once per process (weights read and verified once)."""
    from .. import models

    key = (id(models.get), name)
    if key not in _MODELS:
        _MODELS[key] = models.get(name)
    return _MODELS[key]


@contextlib.contextmanager
def torch_threads(n: int | None):
    """torch's intra-op threads set to ``n`` for the block (None: unchanged). One thread per process is the
    fastest on a shared machine: two threads on two busy cores ran the detector 3-4 times slower."""
    if n is None:
        yield
        return
    try:
        import torch
    except ImportError:  # a model without torch
        yield
        return
    old = torch.get_num_threads()
    if old != n:
        torch.set_num_threads(int(n))
    try:
        yield
    finally:
        if old != n:
            torch.set_num_threads(old)


def _detectors(model):
    """The torchvision detection networks inside ``model`` (its own, a two-stage's fruit model's): their
    ``transform`` resizes every input to ``min_size``, their RPN keeps a fixed number of proposals."""
    out = []
    for m in (model, getattr(model, "fruit_model", None), getattr(model, "extra_model", None)):
        net = getattr(m, "net", None)
        tr = getattr(net, "transform", None)
        if tr is not None and hasattr(tr, "min_size") and hasattr(tr, "max_size") and hasattr(net, "rpn"):
            out.append(net)
    return out


@contextlib.contextmanager
def detector_scale(model, window_hw: tuple[int, int], full_hw: tuple[int, int]):
    """Within the block a torchvision detector treats a ``window_hw`` crop of a ``full_hw`` frame as that part of
    the frame: it scales the crop by the factor it applies to the frame (min(min_size / short side, max_size /
    long side)) instead of resizing it to ``min_size``, and keeps the frame's proposals per pixel (the RPN's
    pre- and post-NMS counts times the crop's share of the frame, at least 100 and 50)."""
    nets = _detectors(model)
    saved = [(n.transform.min_size, n.transform.max_size, dict(n.rpn._pre_nms_top_n), dict(n.rpn._post_nms_top_n))
             for n in nets]
    frac = float(window_hw[0] * window_hw[1]) / float(full_hw[0] * full_hw[1])
    try:
        if frac < 1.0:
            for n in nets:
                tr, rpn = n.transform, n.rpn
                s = min(float(tr.min_size[-1]) / min(full_hw), float(tr.max_size) / max(full_hw))
                tr.min_size = (s * min(window_hw),)
                tr.max_size = s * max(window_hw) + 1.0
                rpn._pre_nms_top_n = {k: max(100, int(v * frac)) for k, v in rpn._pre_nms_top_n.items()}
                rpn._post_nms_top_n = {k: max(50, int(v * frac)) for k, v in rpn._post_nms_top_n.items()}
        yield
    finally:
        for n, (a, b, pre, post) in zip(nets, saved):
            n.transform.min_size, n.transform.max_size = a, b
            n.rpn._pre_nms_top_n, n.rpn._post_nms_top_n = pre, post


def roi_around(box: tuple[float, float, float, float], size: tuple[int, int], *, margin: float = ROI_MARGIN,
               min_px: int = ROI_MIN_PX, scale: float = 1.0) -> tuple[int, int, int, int]:
    """(x0, y0, w, h) window inside a ``size`` = (W, H) image around ``box`` = (x, y, w, h): each side the box's
    times (1 + 2 margin) (times ``scale``), at least ``min_px``, rounded up to ``ROI_ALIGN``, shifted inside."""
    W, H = size
    x, y, bw, bh = box
    cu, cv = x + bw / 2.0, y + bh / 2.0

    def side(b, full):
        s = max(b * (1.0 + 2.0 * margin), float(min_px)) * scale
        s = int(math.ceil(s / ROI_ALIGN) * ROI_ALIGN)
        return min(s, full)

    w, h = side(bw, W), side(bh, H)
    x0 = int(round(cu - w / 2.0))
    y0 = int(round(cv - h / 2.0))
    return min(max(x0, 0), W - w), min(max(y0, 0), H - h), w, h


def touches_inner_edge(mask: np.ndarray, roi: tuple[int, int, int, int], size: tuple[int, int]) -> bool:
    """Whether ``mask`` (the window's) reaches an edge of the window that is not an edge of the image."""
    x0, y0, w, h = roi
    W, H = size
    return bool((x0 > 0 and mask[:, 0].any()) or (y0 > 0 and mask[0].any())
                or (x0 + w < W and mask[:, -1].any()) or (y0 + h < H and mask[-1].any()))


def ego_homography(K: np.ndarray, T_prev: np.ndarray, T_cur: np.ndarray, depth: float) -> np.ndarray:
    """Pixel homography from the previous frame to the current one (camera poses in one frame, 4x4) of the
    plane ``z = depth`` of the previous camera: H = K (R + t n^T / d) K^-1 with X_cur = R X_prev + t."""
    T = np.linalg.solve(T_cur, T_prev)
    R, t = T[:3, :3], T[:3, 3]
    n = np.array([0.0, 0.0, 1.0])
    Hm = K @ (R + np.outer(t, n) / max(float(depth), 1e-3)) @ np.linalg.inv(K)
    return Hm / Hm[2, 2]


def warp_box(Hm: np.ndarray, box: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """The box (x, y, w, h) of ``box``'s corners mapped by the homography."""
    x, y, w, h = box
    c = np.array([[x, y, 1.0], [x + w, y, 1.0], [x, y + h, 1.0], [x + w, y + h, 1.0]]) @ Hm.T
    c = c[:, :2] / c[:, 2:3]
    lo, hi = c.min(0), c.max(0)
    return float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])


def warp_mask(mask: np.ndarray, offset: tuple[int, int], Hm: np.ndarray,
              roi: tuple[int, int, int, int]) -> np.ndarray:
    """A mask given in a window at ``offset`` = (x0, y0) of the previous frame, warped by the full-image
    homography ``Hm`` into the window ``roi`` of the current frame (nearest neighbour)."""
    import cv2

    x0, y0 = offset
    rx, ry, w, h = roi
    A = np.array([[1.0, 0, x0], [0, 1.0, y0], [0, 0, 1.0]])
    B = np.array([[1.0, 0, -rx], [0, 1.0, -ry], [0, 0, 1.0]])
    out = cv2.warpPerspective(np.ascontiguousarray(mask, np.uint8), B @ Hm @ A, (int(w), int(h)),
                              flags=cv2.INTER_NEAREST, borderValue=0)
    return out.astype(bool)


def mask_box(mask: np.ndarray, offset: tuple[int, int] = (0, 0)) -> tuple[float, float, float, float] | None:
    """(x, y, w, h) of a mask's pixels (pixel edges), shifted by ``offset``; None for an empty mask."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return (float(xs.min() + offset[0]), float(ys.min() + offset[1]), float(xs.max() - xs.min() + 1),
            float(ys.max() - ys.min() + 1))


def iou(a: np.ndarray, b: np.ndarray) -> float:
    inter = float(np.count_nonzero(a & b))
    return inter / max(float(np.count_nonzero(a | b)), 1.0)
