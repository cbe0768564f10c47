"""Accuracy-regression suites: run a suite, compare each metric with its baseline, exit 1 on any regression.

A suite (``eval/suites/*.toml``) is a run config (tomatovision.pipeline: ``data``, ``split`` and the
``models`` / ``estimators`` / ``control`` tables) plus its ``name``, its ``baseline`` and, under ``[metrics]``, the
metric paths it checks with their direction and allowance; a baseline
(``eval/baselines/*.json``) gives, per metric path (``stage.key.key``), its ``expected`` value, its
``direction`` (``higher`` or ``lower`` is better) and the ``allowed`` change in the bad direction. A shipped
suite can be named without its path (``ci``: the checkout's eval/suites/ci.toml, or the installed wheel's copy).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from .paths import PACKAGED, is_plain_name, resource
from .pipeline import STAGE_KEYS, ConfigError, read_document


class SuiteError(ConfigError):
    """A suite or baseline file is invalid: names the file and the field."""


@dataclass
class Check:
    metric: str
    expected: float
    direction: str
    allowed: float
    now: float | None

    @property
    def ok(self) -> bool:
        if self.now is None or not math.isfinite(self.now):
            return False
        if self.direction == "higher":
            return self.now >= self.expected - self.allowed
        return self.now <= self.expected + self.allowed

    @property
    def verdict(self) -> str:
        if self.now is None:
            return "MISSING"
        return "ok" if self.ok else "REGRESSED"


def suite_path(name: str | Path) -> Path:
    """``name`` itself, or for a plain name that is no file, the shipped suite ``eval/suites/<name>.toml``."""
    p = Path(name)
    shipped = resource("eval", "suites", f"{name}.toml")
    return shipped if not p.exists() and is_plain_name(str(name)) and shipped.is_file() else p


def read_suite(path: str | Path) -> dict:
    path = suite_path(path)
    suite = read_document(path, "suite file", SuiteError)
    for key in ("name", "data", "baseline"):
        if key not in suite:
            raise SuiteError(path, key, "missing")
        if not isinstance(suite[key], str) or not suite[key]:
            raise SuiteError(path, key, f"must be a non-empty string, got {suite[key]!r}")
    if not any(isinstance(suite.get(k), dict) and suite[k] for k in STAGE_KEYS):
        raise SuiteError(path, "stages", f"needs at least one stage table: {list(STAGE_KEYS)}")
    metrics = suite.get("metrics", {})
    if not isinstance(metrics, dict):
        raise SuiteError(path, "metrics", "must be a table of metric paths")
    for name, m in metrics.items():
        if not isinstance(m, dict):
            raise SuiteError(path, f"metrics.{name}", "must be a table (direction, allowed)")
        if m.get("direction") not in ("higher", "lower"):
            raise SuiteError(path, f"metrics.{name}.direction", "must be 'higher' or 'lower'")
        if "allowed" in m and not (_is_number(m["allowed"]) and m["allowed"] >= 0):
            raise SuiteError(path, f"metrics.{name}.allowed", f"must be a number >= 0, got {m['allowed']!r}")
    suite["_path"] = str(path)
    base = Path(suite["baseline"])  # relative to the suite file
    suite["_baseline_path"] = str(base if base.is_absolute() else path.parent / base)
    return suite


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def read_baseline(path: str | Path, suite: dict | None = None) -> dict[str, dict]:
    """The baseline's metrics, validated; with ``suite``, every metric the suite lists must be in it."""
    path = Path(path)
    doc = read_document(path, "baseline (create it with --update-baseline)", SuiteError)
    if not isinstance(doc, dict):
        raise SuiteError(path, "<json>", f"top level must be an object, got {type(doc).__name__}")
    metrics = doc.get("metrics")
    if not isinstance(metrics, dict):
        raise SuiteError(path, "metrics", "missing or not an object")
    if not metrics:
        raise SuiteError(path, "metrics", "empty: a baseline that checks nothing passes everything "
                                          "(write it with --update-baseline)")
    for name, m in metrics.items():
        if not isinstance(m, dict):
            raise SuiteError(path, f"metrics.{name}", f"must be an object, got {m!r}")
        for key in ("expected", "direction", "allowed"):
            if key not in m:
                raise SuiteError(path, f"metrics.{name}.{key}", "missing")
        for key in ("expected", "allowed"):
            if not _is_number(m[key]):
                raise SuiteError(path, f"metrics.{name}.{key}", f"must be a finite number, got {m[key]!r}")
        if m["allowed"] < 0:
            raise SuiteError(path, f"metrics.{name}.allowed", f"must be >= 0, got {m['allowed']!r}")
        if m["direction"] not in ("higher", "lower"):
            raise SuiteError(path, f"metrics.{name}.direction", f"must be 'higher' or 'lower', got {m['direction']!r}")
    missing = [n for n in (suite or {}).get("metrics", {}) if n not in metrics]
    if missing:
        raise SuiteError(path, f"metrics.{missing[0]}", f"the suite checks {len(missing)} metrics the baseline "
                                                        f"lacks (update it with --update-baseline)")
    return metrics


def flatten(d: dict, prefix: str = "") -> dict[str, float]:
    """Nested metrics to dotted paths (numbers only)."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(flatten(v, key))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = float(v)
    return out


def compare(metrics: dict, baseline: dict[str, dict]) -> list[Check]:
    flat = flatten(metrics)
    return [Check(name, float(b["expected"]), b["direction"], float(b["allowed"]), flat.get(name))
            for name, b in baseline.items()]


def format_checks(checks: list[Check]) -> str:
    w = max([len(c.metric) for c in checks] + [6])
    lines = [f"{'metric':<{w}}  {'baseline':>9}  {'now':>9}  {'allowed':>9}  verdict", "-" * (w + 45)]
    for c in checks:
        now = "-" if c.now is None else f"{c.now:9.4f}"
        sign = "-" if c.direction == "higher" else "+"
        lines.append(f"{c.metric:<{w}}  {c.expected:9.4f}  {now:>9}  {sign}{c.allowed:<8.4f}  {c.verdict}")
    return "\n".join(lines)


def update_baseline(path: str | Path, metrics: dict, old: dict[str, dict] | None, suite: dict) -> dict:
    """Write the current values as the new expected values (keeps directions and allowances)."""
    flat = flatten(metrics)
    spec = suite.get("metrics", {})
    out = {}
    names = list(spec) if spec else list(old or {})
    for name in names:
        if name not in flat:
            raise SuiteError(suite["_path"], f"metrics.{name}", "the suite did not produce this metric")
        prev = (old or {}).get(name, {})
        s = spec.get(name, {})
        out[name] = {"expected": round(flat[name], 6), "direction": s.get("direction", prev.get("direction", "higher")),
                     "allowed": s.get("allowed", prev.get("allowed", 0.02))}
    doc = {"suite": suite["name"], "metrics": out}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")
    return out


def run_suite(path: str | Path, update: bool = False, out_dir: str | Path | None = None,
              progress: bool = False) -> tuple[list[Check], dict]:
    """Run a suite's stages and compare with (or, with ``update``, rewrite) its baseline."""
    import tempfile

    from .pipeline import config_from, load_config, run_stages

    suite = read_suite(path)
    if update and Path(suite["_baseline_path"]).resolve().is_relative_to(PACKAGED):
        raise SuiteError(suite["_path"], "baseline", "is the installed package's copy (read-only): copy the suite "
                                                    "and its baseline elsewhere and update that copy")
    old = None
    if Path(suite["_baseline_path"]).is_file() and not update:
        old = read_baseline(suite["_baseline_path"], suite)  # before any stage runs
    elif Path(suite["_baseline_path"]).is_file():
        try:
            old = read_baseline(suite["_baseline_path"])
        except SuiteError:
            old = None  # --update-baseline rewrites a bad baseline from the suite's own metric table
    elif not update:
        read_baseline(suite["_baseline_path"])  # raises the clear error
    base = load_config()
    doc = {"split": base.split, "seed": base.seed, "resamples": base.resamples, "workers": base.workers}
    doc.update({k: v for k, v in suite.items() if not k.startswith("_") and k not in ("metrics", "baseline", "name")})
    cfg = config_from(doc, path, SuiteError)
    with tempfile.TemporaryDirectory() as tmp:
        metrics, errors = run_stages(cfg, Path(out_dir) if out_dir else Path(tmp), progress)
    if errors:
        raise SuiteError(path, ", ".join(errors), "stage failed: " + "; ".join(errors.values()))
    if update:
        base = update_baseline(suite["_baseline_path"], metrics, old, suite)
        return compare(metrics, base), metrics
    return compare(metrics, old), metrics
