"""The typed run configuration of ``evaluate all`` and the regression suites, read from TOML (pydantic models,
unknown keys are errors; every name is checked against its registry before any stage runs)."""
from __future__ import annotations

import importlib
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from .engine.options import EngineOptions, OptionsError


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


def _names(what: str, module: str, attr: str, extra: tuple[str, ...] = ()):
    """``list[str]`` whose every item must be in ``module.attr`` (a tuple, or a function returning the names;
    imported when a config is validated, not when this module is) or in ``extra``."""
    def check(values: list[str]) -> list[str]:
        known = getattr(importlib.import_module(f"tomatovision.{module}"), attr)
        known = [*extra, *(known() if callable(known) else known)]
        bad = [v for v in values if v not in known]
        if bad:
            raise ValueError(f"unknown {what} {bad[0]!r}; known: {sorted(known)}")
        return values

    return Annotated[list[str], AfterValidator(check)]


ModelNames = _names("model", "models", "available")


class ModelsConfig(_Strict):
    """COCO scoring: the models per task (a model whose weights or extra are missing is reported, not run)."""

    segmentation: ModelNames = []
    detection: ModelNames = []


class RealConfig(_Strict):
    """Fruit models on real photos (a box-only card; box IoU): AP50 with a 95 % interval over resampled photos,
    recall at precision 0.90, PR curves and a gallery of misses (tomatovision.evaluation.real)."""

    data: str = "tomato-real-v1"
    split: str = "test"
    models: ModelNames = []
    resamples: int = Field(200, ge=10)
    gallery: int = Field(6, ge=0)


class ApproachConfig(_Strict):
    methods: _names("approach method", "evaluation.approach", "METHODS") = ["ellipse", "sweep-3d"]


class PoseConfig(_Strict):
    theta_modes: _names("theta mode", "evaluation.pose", "MODES") = ["metric", "conjugate"]


class PositionConfig(_Strict):
    methods: _names("position method", "estimators.position", "METHODS") = ["bbox-mean", "cap-mean"]
    regions: _names("region", "estimators.position", "REGIONS") = ["mask", "box"]


class EstimatorsConfig(_Strict):
    """Whose masks feed the estimators (``gt``, then model names) and each estimator's variants."""

    masks: _names("mask source", "models", "available", extra=("gt",)) = ["gt"]
    approach: ApproachConfig = ApproachConfig()
    pose: PoseConfig = PoseConfig()
    position: PositionConfig = PositionConfig()


ControllerNames = _names("controller", "control.episode_factory", "CONTROLLERS")


def _model_name(value: str | None) -> str | None:
    """A model the control trials can put in the loop (None: none)."""
    if value is not None:
        known = importlib.import_module("tomatovision.models").available()
        if value not in known:
            raise ValueError(f"unknown model {value!r}; known: {sorted(known)}")
    return value


class ControlConfig(_Strict):
    """Each controller with each perception: ``trials`` Monte Carlo trials in ``mode`` under ``conditions``
    ("lab": the papers'; "greenhouse": tomatovision.control.greenhouse); with ``model``, also each of
    ``model_controllers`` with that model in the loop (render mode), ``model_trials`` trials."""

    controllers: ControllerNames = []
    perception: list[Literal["oracle", "estimators"]] = ["oracle"]
    trials: int = Field(100, ge=1)
    mode: Literal["fast", "render"] = "fast"
    conditions: Literal["lab", "greenhouse"] = "lab"
    model: Annotated[str | None, AfterValidator(_model_name)] = None
    model_trials: int = Field(12, ge=1)
    model_controllers: ControllerNames = ["pbvs", "ibvs", "ibvs-fuzzy", "hvsc", "hvsc-fuzzy"]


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
    real: RealConfig | None = None
    estimators: EstimatorsConfig | None = None
    control: ControlConfig | None = None
    _path: str | None = PrivateAttr(None)  # the file it was read from

    @model_validator(mode="after")
    def _engine_combination(self) -> "RunConfig":
        """engine, workers and address together follow the one set of rules (tomatovision.engine.options)."""
        try:
            self.engine_options()
        except OptionsError as e:
            raise ValueError(str(e)) from None
        return self

    def engine_options(self) -> EngineOptions:
        """The run's :class:`~tomatovision.engine.options.EngineOptions`, made once from the config."""
        return EngineOptions(self.engine, self.workers, self.address)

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
        if self.real and self.real.models:
            out.append("real")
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
