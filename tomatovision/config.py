"""The typed run configuration of ``evaluate all`` and the regression suites, read from TOML (pydantic models,
unknown keys are errors; every name is checked against its registry before any stage runs)."""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator  # noqa: F401


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


def _known(values: list[str], known, what: str) -> list[str]:
    bad = [v for v in values if v not in known]
    if bad:
        raise ValueError(f"unknown {what} {bad[0]!r}; known: {sorted(known)}")
    return values


class ModelsConfig(_Strict):
    """COCO scoring: the models per task (a model whose weights or extra are missing is reported, not run)."""

    segmentation: list[str] = []
    detection: list[str] = []

    @field_validator("segmentation", "detection")
    @classmethod
    def _models(cls, v):
        from .models import available

        return _known(v, available(), "model")


class ApproachConfig(_Strict):
    methods: list[str] = ["ellipse", "sweep-3d"]

    @field_validator("methods")
    @classmethod
    def _methods(cls, v):
        from .evaluation.approach import METHODS

        return _known(v, METHODS, "approach method")


class PoseConfig(_Strict):
    theta_modes: list[str] = ["metric", "conjugate"]

    @field_validator("theta_modes")
    @classmethod
    def _modes(cls, v):
        from .evaluation.pose import MODES

        return _known(v, MODES, "theta mode")


class PositionConfig(_Strict):
    methods: list[str] = ["bbox-mean", "cap-mean"]
    regions: list[str] = ["mask", "box"]

    @field_validator("methods")
    @classmethod
    def _methods(cls, v):
        from .estimators.position import METHODS

        return _known(v, METHODS, "position method")

    @field_validator("regions")
    @classmethod
    def _regions(cls, v):
        from .estimators.position import REGIONS

        return _known(v, REGIONS, "region")


class EstimatorsConfig(_Strict):
    """Whose masks feed the estimators (``gt``, then model names) and each estimator's variants."""

    masks: list[str] = ["gt"]
    approach: ApproachConfig = ApproachConfig()
    pose: PoseConfig = PoseConfig()
    position: PositionConfig = PositionConfig()

    @field_validator("masks")
    @classmethod
    def _masks(cls, v):
        from .models import available

        return _known(v, ["gt", *available()], "mask source")


class ControlConfig(_Strict):
    """Each controller with each perception: ``trials`` Monte Carlo trials in ``mode``."""

    controllers: list[str] = []
    perception: list[Literal["oracle", "estimators"]] = ["oracle"]
    trials: int = Field(100, ge=1)
    mode: Literal["fast", "render"] = "fast"

    @field_validator("controllers")
    @classmethod
    def _controllers(cls, v):
        from .control.episode_factory import CONTROLLERS

        return _known(v, CONTROLLERS, "controller")


class RunConfig(_Strict):
    """One run: the dataset (a card or folder) and split, parallelism and engine, and the stages to run (a
    missing stage table is not run)."""

    data: str
    split: str = "test"
    workers: int = Field(1, ge=1)
    engine: Literal["local", "ray"] = "local"
    address: str | None = None  # a Ray cluster (engine "ray"); None: a local Ray with ``workers`` CPUs
    seed: int = 0
    resamples: int = Field(1000, ge=10)
    models: ModelsConfig | None = None
    estimators: EstimatorsConfig | None = None
    control: ControlConfig | None = None
    _path: str | None = PrivateAttr(None)  # the file it was read from

    def updated(self, **changes) -> "RunConfig":
        """A validated copy with ``changes`` (nested stage tables as dicts or config objects)."""
        new = type(self).model_validate({**self.model_dump(), **{
            k: v.model_dump() if isinstance(v, BaseModel) else v for k, v in changes.items()}})
        new._path = self._path
        return new

    def stages(self) -> list[str]:
        """The stage tables present and non-empty, in run order."""
        out = []
        if self.models and (self.models.segmentation or self.models.detection):
            out.append("models")
        if self.estimators and self.estimators.masks:
            out.append("estimators")
        if self.control and self.control.controllers:
            out.append("control")
        return out


def validation_message(e: ValidationError) -> tuple[str, str]:
    """(dotted field, message) of a pydantic error's first problem."""
    err = e.errors()[0]
    field = ".".join(str(x) for x in err["loc"]) or "<document>"
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    return field, msg
