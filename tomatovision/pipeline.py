"""``tomatovision evaluate all``: every stage on one dataset, one report (``reports/<run-id>/``).

Stages: models (COCO metrics per model), estimators (approach / pose / position on ground-truth masks and on
each model's masks, one pass over the frames per mask source), control (each controller with oracle and
in-the-loop perception). ``run_stages`` is shared with the regression suites (tomatovision.regress).
"""
from __future__ import annotations


import json
import sys
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import ValidationError

from . import __version__
from .data.cards import resolve
from .outputs import atomic_dir
from .config import RunConfig, validation_message
from .paths import resource

DEFAULT_CONFIG = resource("eval", "configs", "all.toml")  # the checkout's, or the installed wheel's copy
STAGE_KEYS = ("models", "real", "estimators", "control")


class ConfigError(ValueError):
    """A run config is invalid: names the file and the field."""

    def __init__(self, file, field: str, message: str):
        super().__init__(f"{file}: {field}: {message}")


def read_document(path: str | Path, what: str, error: type[ConfigError] = ConfigError) -> dict:
    """A parsed TOML (``.toml``) or JSON file; ``error`` naming the file when it is missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise error(path, "<file>", f"{what} not found")
    toml = path.suffix == ".toml"
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise error(path, "<encoding>", f"not UTF-8 text: {e}") from None
    try:
        return tomllib.loads(text) if toml else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise error(path, "<toml>" if toml else "<json>", str(e)) from None
    except RecursionError:
        raise error(path, "<toml>" if toml else "<json>", "nested too deeply") from None


def load_config(path: str | Path | None = None) -> RunConfig:
    """A run config (TOML) as a validated :class:`~tomatovision.config.RunConfig`: unknown keys (at any level)
    and unknown names are ConfigErrors naming the file and field; missing top-level keys take the default
    config's (eval/configs/all.toml)."""
    base = tomllib.loads(DEFAULT_CONFIG.read_text())
    path = DEFAULT_CONFIG if path is None else Path(path)
    user = base if path == DEFAULT_CONFIG else read_document(path, "config file")
    unknown = sorted(set(user) - set(RunConfig.model_fields))
    if unknown:
        raise ConfigError(path, unknown[0], f"unknown key; known: {sorted(RunConfig.model_fields)}")
    cfg = config_from({**base, **user}, path)
    cfg._path = str(path)
    return cfg


def config_from(doc: dict, path: str | Path = "<config>", error: type[ConfigError] = ConfigError) -> RunConfig:
    """``doc`` validated as a RunConfig; ``error(path, field, message)`` otherwise."""
    try:
        return RunConfig.model_validate(doc)
    except ValidationError as e:
        field, msg = validation_message(e)
        raise error(path, field, msg) from None


# ---- stages ----------------------------------------------------------------------------------------------------

def _ready(name: str) -> str | None:
    """None when the model can run, else why not (missing weights or extra)."""
    from .models import info

    status = info(name)["status"]
    return None if status == "ready" else status


def mask_sources(cfg: RunConfig) -> list[str]:
    """Every mask source of the run in order: gt (for the estimators), then each model of either stage."""
    out = []
    if cfg.estimators and "gt" in cfg.estimators.masks:
        out.append("gt")
    names = [*(cfg.estimators.masks if cfg.estimators else []),
             *((cfg.models.segmentation + cfg.models.detection) if cfg.models else [])]
    for n in names:
        if n != "gt" and n not in out:
            out.append(n)
    return out


def _evaluators(cfg: RunConfig, source: str) -> tuple[list, list, bool]:
    """The evaluators of one pass over the frames with ``source``'s masks: (COCO tasks, evaluators, estimators)."""
    from .evaluation import ApproachEvaluator, PoseEvaluator, PositionEvaluator
    from .evaluation.coco import CocoEvaluator

    tasks = [t for t in ("segmentation", "detection") if cfg.models and source in getattr(cfg.models, t)]
    evs: list = [CocoEvaluator(t) for t in tasks]
    est = cfg.estimators
    with_estimators = bool(est and source in est.masks)
    if with_estimators:
        kw = dict(seed=cfg.seed, n_resamples=cfg.resamples)
        evs += [ApproachEvaluator(tuple(est.approach.methods), **kw), PoseEvaluator(tuple(est.pose.theta_modes), **kw),
                PositionEvaluator(tuple(est.position.methods), tuple(est.position.regions), **kw)]
    return tasks, evs, with_estimators


@dataclass
class RunResult:
    """Every stage's result objects: ``models[task][name]`` (CocoResult, or the reason it was skipped),
    ``estimators[source][task]`` (EvaluationResult), ``control[controller][perception]`` (ControlResult)."""

    models: dict = field(default_factory=dict)
    real: dict = field(default_factory=dict)
    estimators: dict = field(default_factory=dict)
    control: dict = field(default_factory=dict)
    skipped_mask_sources: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)

    def doc(self) -> dict:
        """The metrics.json layout (stage -> ... -> metrics), what the regression suites' metric paths name."""
        out: dict = {}
        if self.models or "models" in self.seconds:
            out["models"] = {t: {n: r if isinstance(r, dict) else {**r.metrics, "timing": r.timing}
                                 for n, r in per.items()} for t, per in self.models.items()}
            out["models"]["seconds"] = self.seconds.get("models", 0.0)
        if self.real or "real" in self.seconds:
            out["real"] = {n: r if isinstance(r, dict) else {**r.metrics, "timing": r.timing}
                           for n, r in self.real.items()}
            out["real"]["seconds"] = self.seconds.get("real", 0.0)
        if self.estimators or "estimators" in self.seconds:
            out["estimators"] = {s: {t: {**r.metrics, "timing": r.timing} for t, r in per.items()}
                                 for s, per in self.estimators.items()}
            if self.skipped_mask_sources:
                out["estimators"]["skipped_mask_sources"] = list(self.skipped_mask_sources)
            out["estimators"]["seconds"] = self.seconds.get("estimators", 0.0)
        if self.control or "control" in self.seconds:
            out["control"] = {c: {p: r.metrics for p, r in per.items()} for c, per in self.control.items()}
            out["control"]["seconds"] = self.seconds.get("control", 0.0)
        return out


def stage_frames(cfg: RunConfig, data, out: Path, progress: bool, errors: dict, res: RunResult) -> None:
    """The models and estimators stages in one pass over the frames per mask source: a model predicts once per
    frame, and its predictions feed its COCO scoring and the estimators. ``data``: the run's dataset, opened once
    (:class:`~tomatovision.engine.frames.OpenDataset`). A failed pass is recorded in ``errors`` under the stages
    it served; the other passes still run."""
    from .engine.frames import run
    from .models import get

    for source in mask_sources(cfg):
        tasks, evs, with_est = _evaluators(cfg, source)
        stages = [s for s, on in (("models", tasks), ("estimators", with_est)) if on]
        for s in stages:
            res.seconds.setdefault(s, 0.0)
        why = None if source == "gt" else _ready(source)
        if why:
            for t in tasks:
                res.models.setdefault(t, {})[source] = {"skipped": why}
            if with_est:
                res.skipped_mask_sources.append(source)
            continue
        t0 = time.perf_counter()
        try:
            results = run(evs, data, split=cfg.split, masks=source if source == "gt" else get(source),
                          progress=progress, options=cfg.engine_options())
        except Exception as e:  # a failed pass is reported and fails the run; the other passes still run
            for s in stages:
                errors[s] = (errors[s] + "; " if s in errors else "") + f"{source}: {type(e).__name__}: {e}"
                (out / s).mkdir(parents=True, exist_ok=True)
                (out / s / f"error-{source}.txt").write_text(traceback.format_exc())
            continue
        for r in results:
            if r.task in tasks:
                r.save(out / "models" / f"{r.task}-{source}")
                res.models.setdefault(r.task, {})[source] = r
            else:
                r.save(out / "estimators" / source / r.task)
                res.estimators.setdefault(source, {})[r.task] = r
        for s in stages:  # a shared pass counts for both stages
            res.seconds[s] = round(res.seconds[s] + time.perf_counter() - t0, 2)


def stage_real(cfg: RunConfig, out: Path, progress: bool, errors: dict, res: RunResult) -> None:
    """Each fruit model on the real card's split (box IoU): ``res.real[name]`` (tomatovision.evaluation.real)."""
    from .data import load
    from .engine.frames import open_run_dataset, run
    from .evaluation.real import add_real_metrics
    from .evaluation.coco import CocoEvaluator
    from .models import get

    from .synth.cards import build_card

    rc = cfg.real
    path = (Path(rc.data) if Path(rc.data).is_dir() else build_card(rc.data, progress=False)[0]).resolve()
    opened = open_run_dataset(load(path, check_images=False))  # once: every model's scoring and gallery read it
    split = opened.whole.split(rc.split)
    for name in rc.models:
        why = _ready(name)
        if why:
            res.real[name] = {"skipped": why}
            continue
        try:
            model = get(name)
            if "fruit" not in model.classes:
                res.real[name] = {"skipped": f"{name} has no fruit class ({', '.join(model.classes)})"}
                continue
            (r,) = run([CocoEvaluator("detection", only=("fruit",))], opened, split=rc.split, masks=model,
                       progress=progress, options=cfg.engine_options())
            add_real_metrics(r, split, out / name, rc.resamples, cfg.seed, rc.gallery)
        except Exception as e:  # a failed model is reported and fails the run; the others still run
            errors["real"] = (errors["real"] + "; " if "real" in errors else "") + f"{name}: {type(e).__name__}: {e}"
            (out / name).mkdir(parents=True, exist_ok=True)
            (out / name / "error.txt").write_text(traceback.format_exc())
            continue
        r.save(out / name)
        res.real[name] = r


def stage_control(cfg: RunConfig, out: Path, progress: bool, res: RunResult) -> None:
    """Each controller with each perception: success rate, time, errors (tomatovision.control.evaluate)."""
    from .control.episode_factory import TrialConfig
    from .control.evaluate import run_control

    c = cfg.control
    opts = cfg.engine_options()
    threads = opts.threads or 1  # torch threads inside a trial (trials in parallel go to the workers)
    for ctrl in c.controllers:
        for perception in c.perception:
            r = run_control(TrialConfig(ctrl, mode=c.mode, perception=perception, conditions=c.conditions,
                                        threads=threads), c.trials, cfg.seed, out / f"{ctrl}-{perception}",
                            plots=False, options=opts, progress=progress)
            res.control.setdefault(ctrl, {})[perception] = r
    if c.model is None:
        return
    for ctrl in c.model_controllers:  # the model in the loop: render mode, its masks into the estimators
        r = run_control(TrialConfig(ctrl, mode="render", perception="estimators", model=c.model,
                                    conditions=c.conditions, threads=threads), c.model_trials, cfg.seed,
                        out / f"{ctrl}-model-{c.model}", plots=False, options=opts, progress=progress)
        res.control.setdefault(ctrl, {})[f"model:{c.model}"] = r


def run_stage_results(cfg: RunConfig, out_dir: Path, progress: bool = False, fail_fast: bool = False,
                      data=None) -> tuple[RunResult, dict]:
    """Run the config's stages; returns (the result objects, errors by stage). ``data``: the run's dataset
    already opened (:class:`~tomatovision.engine.frames.OpenDataset`; default: opened here, once, when a stage
    reads frames)."""
    from .engine.frames import open_run_dataset

    if isinstance(cfg, dict):
        cfg = config_from(cfg)
    res, errors = RunResult(), {}
    stages = cfg.stages()
    if data is None and ("models" in stages or "estimators" in stages):
        data = open_run_dataset(resolve(cfg.data).resolve())
    from .engine.ray_engine import session

    with session(cfg.engine, cfg.address, cfg.workers):  # one Ray connection for the whole run
        if "models" in stages or "estimators" in stages:
            stage_frames(cfg, data, out_dir, progress, errors, res)
            if fail_fast and errors:
                raise RuntimeError("; ".join(errors.values()))
        if "real" in stages:
            t0 = time.perf_counter()
            stage_real(cfg, out_dir / "real", progress, errors, res)
            res.seconds["real"] = round(time.perf_counter() - t0, 2)
            if fail_fast and errors:
                raise RuntimeError("; ".join(errors.values()))
        if "control" in stages:
            t0 = time.perf_counter()
            res.seconds["control"] = 0.0
            try:
                stage_control(cfg, out_dir / "control", progress, res)
            except Exception as e:  # a failed stage is reported and fails the run; the others still ran
                if fail_fast:
                    raise
                errors["control"] = f"{type(e).__name__}: {e}"
                (out_dir / "control").mkdir(parents=True, exist_ok=True)
                (out_dir / "control" / "error.txt").write_text(traceback.format_exc())
            res.seconds["control"] = round(time.perf_counter() - t0, 2)
    return res, errors


def run_stages(cfg: RunConfig, out_dir: Path, progress: bool = False, fail_fast: bool = False) -> tuple[dict, dict]:
    """:func:`run_stage_results` as (the metrics.json stage layout, errors by stage)."""
    res, errors = run_stage_results(cfg, out_dir, progress, fail_fast)
    return res.doc(), errors


# ---- the run -----------------------------------------------------------------------------------------------------

def weights_digests() -> dict:
    """sha256 of every shipped checkpoint (weights/manifest)."""
    try:
        from .models import weights as w

        return {e["name"]: e.get("sha256") for e in w.read_manifest()}
    except Exception as e:  # no manifest yet, or a bad one: recorded, not fatal for the record
        return {"error": f"{type(e).__name__}: {e}"}


def evaluate_all(cfg: RunConfig, reports: str | Path = "reports", run_id: str | None = None,
                 progress: bool = True) -> tuple[Path, dict, dict]:
    """Run every stage and write ``reports/<run-id>/`` atomically (``tomatovision.outputs.atomic_dir``)."""
    from .report.build import build_report

    if isinstance(cfg, dict):
        cfg = config_from(cfg)
    run_id = run_id or time.strftime("%Y%m%d-%H%M%S")
    reports = Path(reports)
    final = reports / run_id
    from .engine.frames import open_run_dataset

    with atomic_dir(final) as tmp:  # an existing run folder is refused (OutputExists, a FileExistsError)
        opened = open_run_dataset(resolve(cfg.data).resolve())  # once for the whole run, with its provenance
        prov = opened.provenance  # before the stages: a mismatch warns at the start
        started = time.time()
        results, errors = run_stage_results(cfg, tmp, progress, data=opened)
        metrics = results.doc()
        run = {"run_id": run_id, "version": __version__,
               "started": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(started)),
               "seconds": round(time.time() - started, 1), "python": sys.version.split()[0],
               "config": cfg.model_dump(), "config_file": getattr(cfg, "_path", None),
               "dataset": {**prov["dataset"], "name": cfg.data, "sha256": prov["dataset"]["annotations_sha256"]},
               "environment": prov["environment"], "split": cfg.split, "weights": weights_digests(),
               "errors": errors}
        doc = {"run": run, **metrics}
        (tmp / "metrics.json").write_text(json.dumps(doc, indent=1, default=str, allow_nan=False))
        summary = build_report(tmp, run, results)
        (tmp / "summary.txt").write_text(summary + "\n")
    return final, doc, errors


