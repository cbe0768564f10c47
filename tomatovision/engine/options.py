"""The values of one run, resolved once at the boundary (command line, TOML config, Python call) and passed down
whole, as ultralytics' validator carries one settings namespace:

* :class:`EngineOptions`: how the items are executed (engine, workers, Ray address, torch threads);
* :class:`MaskSource`: whose masks the evaluators score (ground truth, a model with its weights and class map,
  or a COCO results file with its class map and how it names images) and at which score threshold.

Every default lives here, and every combination is checked here (``OptionsError``, a ValueError naming the
option), so a command, a config file and a Python caller get the same rules.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

ENGINES = ("local", "ray")
MATCH_BY = ("id", "file_name")  # a predictions file names images by the dataset's ids, or by file names
DEFAULT_SCORE_THRESHOLD = 0.5  # a model that records no operating threshold is scored at this one
MAPPED_CHECKPOINTS = ("yolo-seg", "mask-rcnn")  # models whose checkpoint's classes --classes maps


class OptionsError(ValueError):
    """A combination of run options that cannot work; the message names the options."""


@dataclass(frozen=True)
class EngineOptions:
    """How a run's items (frames, control trials) are executed; results equal a serial run's."""

    engine: str = "local"
    workers: int = 1
    address: str | None = None  # a Ray cluster (engine "ray"); None: a local Ray with ``workers`` CPUs
    threads: int | None = None  # torch threads of a model's inference (None: torch's own)

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise OptionsError(f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise OptionsError(f"workers must be a whole number >= 1, got {self.workers!r}")
        if self.address and self.engine != "ray":
            raise OptionsError("--address is a Ray cluster's: give --engine ray with it (engine = \"ray\")")
        if self.threads is not None and (not isinstance(self.threads, int) or self.threads < 1):
            raise OptionsError(f"threads must be a whole number >= 1, got {self.threads!r}")

    def apply_threads(self) -> None:
        """torch.set_num_threads(threads) when given (a model's inference; recorded beside its latency)."""
        if self.threads:
            import torch

            torch.set_num_threads(int(self.threads))


def is_predictions_file(masks) -> bool:
    return isinstance(masks, (str, Path)) and str(masks).lower().endswith(".json")


@dataclass(frozen=True)
class MaskSource:
    """Whose masks are scored: ``masks`` "gt", a model name (or a model object), or a COCO results file
    (``*.json``); ``weights`` a model's checkpoint; ``classes`` a predictions file's (or a yolo-seg / mask-rcnn
    checkpoint's) class map (as :func:`tomatovision.models.predictions.parse_classes` gives it);
    ``score_threshold`` the operating threshold (None: :func:`operating_threshold` decides); ``match_by`` how a
    predictions file names images."""

    masks: object = "gt"
    weights: str | None = None
    classes: dict | None = None
    score_threshold: float | None = None
    match_by: str = "id"

    @property
    def kind(self) -> str:
        """"gt", "file" (a predictions file), "model" (a zoo name) or "object" (a model object)."""
        if isinstance(self.masks, str) and self.masks == "gt":
            return "gt"
        if is_predictions_file(self.masks):
            return "file"
        return "model" if isinstance(self.masks, str) else "object"

    def __post_init__(self) -> None:
        kind = self.kind
        if self.match_by not in MATCH_BY:
            raise OptionsError(f"--match-by must be one of {', '.join(MATCH_BY)}, got {self.match_by!r}")
        if self.match_by != "id" and kind != "file":
            raise OptionsError("--match-by matches a predictions file's records to images: give it with a "
                               "predictions file (FILE.json)")
        if self.weights is not None and kind != "model":
            raise OptionsError("--weights is for a model (--masks MODEL / --model NAME): a checkpoint path or "
                               "manifest name")
        if self.classes is not None and kind != "file" and not (kind == "model" and self.masks in MAPPED_CHECKPOINTS):
            raise OptionsError(f"--classes maps a predictions file's categories (FILE.json) or a yolo-seg / "
                               f"mask-rcnn checkpoint's classes; {self.name} has its own")
        if self.score_threshold is not None and not 0 <= float(self.score_threshold) <= 1:
            raise OptionsError(f"--score-threshold must be in [0, 1], got {self.score_threshold!r}")
        if kind == "gt" and self.score_threshold is not None:
            raise OptionsError("--score-threshold is a model's or a predictions file's: the ground truth has no "
                               "scores")

    @property
    def name(self) -> str:
        """What the reports call the source: "gt", the model's name, or ``predictions:<file name>``."""
        if self.kind == "file":
            return f"predictions:{Path(self.masks).name}"
        if self.kind == "object":
            return getattr(self.masks, "name", "") or type(self.masks).__name__
        return str(self.masks)


def operating_threshold(model, override: float | None = None) -> tuple[float, str]:
    """The one rule for a model's operating score threshold and where it came from: ``override`` (the user's
    --score-threshold), else the model's own ``score_threshold`` (its checkpoint's or manifest's), else
    DEFAULT_SCORE_THRESHOLD."""
    if override is not None:
        return float(override), "--score-threshold"
    own = getattr(model, "score_threshold", None)
    if own is not None:
        return float(own), getattr(model, "threshold_source", "model default")
    return DEFAULT_SCORE_THRESHOLD, "default 0.5"


def as_mask_source(masks) -> MaskSource:
    """``masks`` as a MaskSource (a MaskSource itself, or ``"gt"`` / a model name / a file / a model object)."""
    return masks if isinstance(masks, MaskSource) else MaskSource(masks)


LOCAL = EngineOptions()
