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
from pathlib import Path

from . import __version__
from .data.cards import resolve
from .data.provenance import provenance
from .outputs import atomic_dir
from .paths import REPO

DEFAULT_CONFIG = REPO / "eval" / "configs" / "all.toml"
STAGE_KEYS = ("models", "estimators", "control")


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


def load_config(path: str | Path | None = None) -> dict:
    """A run config (TOML); unknown top-level keys are an error, missing ones take the default config's."""
    base = tomllib.loads(DEFAULT_CONFIG.read_text())
    if path is None:
        base["_path"] = str(DEFAULT_CONFIG)
        return base
    path = Path(path)
    user = read_document(path, "config file")
    unknown = sorted(set(user) - set(base))
    if unknown:
        raise ConfigError(path, unknown[0], f"unknown key; known: {sorted(base)}")
    cfg = {**base, **user}
    cfg["_path"] = str(path)
    return cfg


# ---- stages ----------------------------------------------------------------------------------------------------

def stage_models(cfg: dict, data: Path, out: Path, progress: bool) -> dict:
    """COCO box / mask metrics of each configured model (task -> model -> metrics, or {"skipped": reason})."""
    from .metrics.model_eval import evaluate_model
    from .models import get, info

    res: dict = {}
    for task, names in cfg.get("models", {}).items():
        for name in names:
            status = info(name)["status"]
            if status != "ready":
                res.setdefault(task, {})[name] = {"skipped": status}
                continue
            m = evaluate_model(get(name), data, cfg["split"], out=out / f"{task}-{name}", task=task,
                               progress=progress)
            res.setdefault(task, {})[name] = m
    return res


def _mask_sources(cfg: dict) -> list[str]:
    from .models import info

    out = []
    for m in cfg.get("estimators", {}).get("masks", ["gt"]):
        if m == "gt" or info(m)["status"] == "ready":
            out.append(m)
    return out


def stage_estimators(cfg: dict, data: Path, out: Path, progress: bool) -> dict:
    """Approach, pose and position per mask source (ground truth, then each ready model)."""
    from .evaluation import ApproachEvaluator, PoseEvaluator, PositionEvaluator, run

    est = cfg.get("estimators", {})
    kw = dict(seed=int(cfg.get("seed", 0)), n_resamples=int(cfg.get("resamples", 1000)))
    res: dict = {}
    for masks in _mask_sources(cfg):
        evs = [ApproachEvaluator(tuple(est.get("approach", {}).get("methods", ("ellipse", "sweep-3d"))), **kw),
               PoseEvaluator(tuple(est.get("pose", {}).get("theta_modes", ("metric", "conjugate"))), **kw),
               PositionEvaluator(tuple(est.get("position", {}).get("methods", ("bbox-mean", "cap-mean"))),
                                 tuple(est.get("position", {}).get("regions", ("mask", "box"))), **kw)]
        results = run(evs, data, split=cfg["split"], masks=masks, progress=progress,
                      workers=int(cfg.get("workers", 1)))
        res[masks] = {}
        for r in results:
            r.save(out / masks / r.task)
            res[masks][r.task] = {**r.metrics, "timing": r.timing}
    skipped = [m for m in est.get("masks", []) if m not in res]
    if skipped:
        res["skipped_mask_sources"] = skipped
    return res


def stage_control(cfg: dict, data: Path, out: Path, progress: bool) -> dict:
    """Each controller with each perception: success rate, time, errors (tomatovision.control.evaluate)."""
    from .control.evaluate import evaluate

    c = cfg.get("control", {})
    res: dict = {}
    for ctrl in c.get("controllers", []):
        for perception in c.get("perception", ["oracle"]):
            m = evaluate(ctrl, int(c.get("trials", 100)), int(cfg.get("seed", 0)), out / f"{ctrl}-{perception}",
                         mode=c.get("mode", "fast"), perception=perception, plots=False,
                         workers=int(cfg.get("workers", 1)), progress=progress)
            res.setdefault(ctrl, {})[perception] = m
    return res


STAGES = {"models": stage_models, "estimators": stage_estimators, "control": stage_control}


def run_stages(cfg: dict, out_dir: Path, progress: bool = False, fail_fast: bool = False) -> tuple[dict, dict]:
    """Run the config's stages; returns (metrics by stage, errors by stage)."""
    data = resolve(cfg["data"]).resolve()
    metrics, errors = {}, {}
    for name in STAGE_KEYS:
        if not cfg.get(name):
            continue
        t0 = time.perf_counter()
        try:
            metrics[name] = STAGES[name](cfg, data, out_dir / name, progress)
            metrics[name]["seconds"] = round(time.perf_counter() - t0, 2)
        except Exception as e:  # a failed stage is reported and fails the run; the others still run
            if fail_fast:
                raise
            errors[name] = f"{type(e).__name__}: {e}"
            (out_dir / name).mkdir(parents=True, exist_ok=True)
            (out_dir / name / "error.txt").write_text(traceback.format_exc())
    return metrics, errors


# ---- the run -----------------------------------------------------------------------------------------------------

def weights_digests() -> dict:
    """sha256 of every shipped checkpoint (weights/manifest)."""
    try:
        from .models import weights as w

        return {e["name"]: e.get("sha256") for e in w.read_manifest()}
    except Exception as e:  # no manifest yet, or a bad one: recorded, not fatal for the record
        return {"error": f"{type(e).__name__}: {e}"}


def evaluate_all(cfg: dict, reports: str | Path = "reports", run_id: str | None = None,
                 progress: bool = True) -> tuple[Path, dict, dict]:
    """Run every stage and write ``reports/<run-id>/`` atomically (``tomatovision.outputs.atomic_dir``)."""
    from .report.build import build_report

    run_id = run_id or time.strftime("%Y%m%d-%H%M%S")
    reports = Path(reports)
    final = reports / run_id
    with atomic_dir(final) as tmp:  # an existing run folder is refused (OutputExists, a FileExistsError)
        data = resolve(cfg["data"]).resolve()
        prov = provenance(data, cfg["data"])  # before the stages: a mismatch warns at the start
        started = time.time()
        metrics, errors = run_stages(cfg, tmp, progress)
        run = {"run_id": run_id, "version": __version__,
               "started": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(started)),
               "seconds": round(time.time() - started, 1), "python": sys.version.split()[0],
               "config": {k: v for k, v in cfg.items() if not k.startswith("_")}, "config_file": cfg.get("_path"),
               "dataset": {**prov["dataset"], "name": cfg["data"], "sha256": prov["dataset"]["annotations_sha256"]},
               "environment": prov["environment"], "split": cfg["split"], "weights": weights_digests(),
               "errors": errors}
        doc = {"run": run, **metrics}
        (tmp / "metrics.json").write_text(json.dumps(doc, indent=1, default=str, allow_nan=False))
        summary = build_report(tmp, doc)
        (tmp / "summary.txt").write_text(summary + "\n")
    return final, doc, errors


