"""The next step the report proposes for a missed or undecided figure: a command the user can run."""
from __future__ import annotations

import math

TRAINABLE = {"faster-rcnn": "detection", "yolo-seg": "segmentation", "stem-seg": "segmentation",
             "mask-rcnn": "segmentation"}
TRAINED_BY = {"two-stage": "stem-seg", "unet-seg": None, "cr-threshold": None}  # whose training helps, if any


def train_model(model: str, data: str, what: str = "") -> str:
    """Train ``model`` (or the part of it that learns) on ``data`` and score the new checkpoint."""
    name = model if model in TRAINABLE else TRAINED_BY.get(model)
    if name is None:
        return (f"{model} is not trained: score a trained model instead (e.g. faster-rcnn; `tomatovision models "
                f"list`), or inspect the misses with `tomatovision review {data}`")
    task = TRAINABLE[name]
    return (f"train {name} on more labelled frames{what}: `tomatovision train {name} --data {data} --out runs/{name}`, "
            f"then `tomatovision evaluate {task} --data {data} --model {name} --weights runs/{name}/model.pt "
            f"--out reports/{name}`")


def estimator(task: str, data: str, split: str, masks: str) -> str:
    """Rerun one estimator stage alone for its per-fruit table and galleries."""
    cmd = f"`tomatovision evaluate {task} --data {data} --split {split} --masks {masks} --out reports/{task}`"
    if masks == "gt":
        return f"the estimator misses on ground-truth masks: see its worst fruits (gallery below) and {cmd}"
    return (f"compare with the same figure on ground-truth masks (section {task}-gt): if that one is met, "
            f"{masks}'s masks are the cause ({train_model(masks, data)}); per fruit: {cmd}")


def control(ctrl: str, perception: str, trials: int) -> str:
    """See where a controller fails: its per-trial table and a sweep."""
    return (f"see its failures (per_trial.csv, column failure) and where it breaks: `tomatovision evaluate control "
            f"--controller {ctrl} --perception {perception} --trials {trials} --sweep noise --sweep distance "
            f"--out reports/{ctrl}`")


def more_trials(ctrl: str, perception: str, n: int) -> str:
    return f"`tomatovision evaluate control --controller {ctrl} --perception {perception} --trials {n} --out reports/{ctrl}`"


SYNTH_SPLITS = {"train": 0.7, "val": 0.15, "test": 0.15}  # tomatovision synth's split fractions (synth/generator.py)


def more_frames(data: str, split: str, synthetic: bool, per_frame: float | None, n: int) -> str:
    """Where about ``n`` observations (``per_frame`` of them per frame) come from: the generator for synthetic
    data, labelling otherwise."""
    frames = math.ceil(n / per_frame) if per_frame else n
    if synthetic and split in SYNTH_SPLITS:
        return (f"a larger synthetic set with about {frames} {split} frames: `tomatovision synth --out data/more "
                f"--frames {math.ceil(frames / SYNTH_SPLITS[split])} --seed 1`, then rerun with data = \"data/more\"")
    return f"label frames (`tomatovision review {data}`) until the {split} split holds about {frames}, and rerun"
