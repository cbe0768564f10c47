"""Dependencies point one way, at module level or inside a function: the dataset layer (``tomatovision.data``)
never imports the generator (``tomatovision.synth``), the estimators never import the control simulation, and
``tomatovision.geometry`` imports nothing of tomatovision."""
from __future__ import annotations

import ast
from pathlib import Path

import tomatovision

PKG = Path(tomatovision.__file__).resolve().parent


def _imports(src: str, package: str) -> set[str]:
    """Absolute names of every module the source imports (relative imports resolved against ``package``)."""
    out = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def _offenders(files, forbidden: str) -> list[str]:
    out = []
    for path in files:
        rel = path.relative_to(PKG.parent).with_suffix("")
        bad = sorted(m for m in _imports(path.read_text(), ".".join(rel.parts[:-1]))
                     if m == forbidden or m.startswith(forbidden + "."))
        out += [f"{path.relative_to(PKG.parent)}: {m}" for m in bad]
    return out


def test_data_never_imports_synth():
    offenders = _offenders(sorted((PKG / "data").rglob("*.py")), "tomatovision.synth")
    assert not offenders, "tomatovision.data imports tomatovision.synth:\n" + "\n".join(offenders)


def test_estimators_never_import_control_and_geometry_imports_nothing_of_the_package():
    offenders = _offenders(sorted((PKG / "estimators").rglob("*.py")), "tomatovision.control")
    offenders += _offenders([PKG / "geometry.py"], "tomatovision")
    assert not offenders, "imports against the layering:\n" + "\n".join(offenders)


def test_the_import_check_sees_relative_imports():
    assert "tomatovision.synth.generator" in _imports("from ..synth.generator import generate", "tomatovision.data")
    assert "tomatovision.synth" in _imports("from .. import synth", "tomatovision.data")
    assert "tomatovision.synth" in _imports("def f():\n    import tomatovision.synth\n", "tomatovision.data")


def test_the_engine_and_the_matcher_point_down_only():
    """engine (the runner of every stage) knows no stage: it never imports the evaluators, metrics, control,
    report or pipeline; the matcher imports only the data model; the report never imports a stage."""
    up = ("tomatovision.evaluation", "tomatovision.metrics", "tomatovision.control", "tomatovision.report",
          "tomatovision.pipeline", "tomatovision.estimators")
    offenders = [o for m in up for o in _offenders(sorted((PKG / "engine").rglob("*.py")), m)]
    for m in ("tomatovision.evaluation", "tomatovision.metrics", "tomatovision.models", "tomatovision.engine",
              "tomatovision.control", "tomatovision.data"):
        offenders += _offenders([PKG / "matching.py"], m)
    for m in ("tomatovision.evaluation", "tomatovision.metrics", "tomatovision.control", "tomatovision.engine"):
        offenders += _offenders(sorted((PKG / "report").rglob("*.py")), m)
    assert not offenders, "imports against the layering:\n" + "\n".join(offenders)
