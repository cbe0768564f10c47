"""The papers' published figures, shown beside ours (/work/shared/papers/*.txt; no paper reports pose errors)."""
from __future__ import annotations

# Table 2 of approach-direction-ellipse-yolov8.txt: approach accuracy by peduncle category (15 fruits each,
# YOLOv8 instance masks, real images); "Ave." is the mean of the three category accuracies.
APPROACH = {
    "source": "approach-direction-ellipse-yolov8.txt, Table 2",
    "method": "ellipse",
    "accuracy": {"I": 0.800, "II": 0.600, "III": 0.933, "mean": 0.777},
    "n_per_category": 15,
}

# Table I of soft-gripper-faster-rcnn-sphere-fit.txt: mean position error per staged scene (bbox-mean on
# Faster R-CNN boxes, D405, polystyrene fruits, 3 viewpoints per scene).
POSITION = {
    "source": "soft-gripper-faster-rcnn-sphere-fit.txt, Table I",
    "method": "bbox-mean",
    "region": "box",
    "statistic": "mean_mm",
    "scenes": {
        "A": {"objects": 1, "error_mm": 16.3, "sd_mm": 0.6},
        "B": {"objects": 2, "error_mm": 30.7, "sd_mm": 1.0},
        "C": {"objects": 3, "error_mm": 40.6, "sd_mm": 2.4},
        "D": {"objects": 4, "error_mm": 28.2, "sd_mm": 2.1},
    },
    "range_mm": (16.3, 40.6),
}
