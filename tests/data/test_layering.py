"""Dependencies point one way, at module level or inside a function: the dataset layer (``tomatovision.data``)
never imports the generator (``tomatovision.synth``), the estimators never import the control simulation or the
generator, no module imports another that imports it back (no circles), and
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


def test_estimators_never_import_control_or_the_generator_and_geometry_imports_nothing_of_the_package():
    """Perception uses the camera's model (tomatovision.camera, tomatovision.depth_noise), never the generator."""
    offenders = _offenders(sorted((PKG / "estimators").rglob("*.py")), "tomatovision.control")
    offenders += _offenders(sorted((PKG / "estimators").rglob("*.py")), "tomatovision.synth")
    offenders += _offenders([PKG / "depth_noise.py", PKG / "camera.py"], "tomatovision.synth")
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


def _module_graph() -> dict[str, set[str]]:
    """Every module of the package (not the packages' ``__init__``) -> the modules it imports (at module level
    or inside a function), by dotted name."""
    mods, inits = {}, set()
    for p in sorted(PKG.rglob("*.py")):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            inits.add(".".join(parts[:-1]))
        else:
            mods[".".join(parts)] = p
    graph = {}
    for name, p in mods.items():
        deps = set()
        for m in _imports(p.read_text(), name.rpartition(".")[0]):
            while m and m not in mods and m not in inits:
                m = m.rpartition(".")[0]
            if m in mods and m != name:
                deps.add(m)
        graph[name] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, n = {}, {}, set(), [], [], 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = n
        n += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = n
                n += 1
                stack.append(w)
                on.add(w)
                work.append((w, iter(sorted(graph[w]))))
            elif w in on:
                low[v] = min(low[v], index[w])
    return out


def test_no_import_circles():
    """No two modules import each other, directly or round a longer circle, even lazily inside a function."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    circles = _cycles(_module_graph())
    assert not circles, "import circles:\n" + "\n".join(" <-> ".join(c) for c in circles)


def test_names_say_what_they_hold():
    """``*Result`` is an evaluator's result (``engine.base.Result``); a per-fruit output of an estimator is an
    ``*Estimate``. No class in ``tomatovision.estimators`` is called ``...Result``."""
    bad = []
    for path in sorted((PKG / "estimators").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and node.name.endswith("Result"):
                bad.append(f"{path.name}:{node.lineno} {node.name}")
    assert not bad, bad
    from tomatovision.engine.base import Result
    from tomatovision.evaluation import coco, control
    assert issubclass(coco.CocoResult, Result) and issubclass(control.ControlResult, Result)
