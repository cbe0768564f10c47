"""A non-editable install: a wheel built from the working tree (offline, .venv's pip and setuptools), installed
into a scratch venv that sees .venv's locked dependencies but not its editable tomatovision, then used from a
folder outside the checkout. Also: pyproject keeps ranges that the lock satisfies, and every import is declared."""
from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest
from packaging.requirements import Requirement

import tomatovision
from tomatovision import paths
from tomatovision.environment import read_lock

REPO = paths.REPO
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
SOURCES = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "tomatovision", "datasets", "eval", "weights")
# imported only where the feature is used, installed by an extra (ultralytics: apart, see pyproject's yolo)
OPTIONAL = {"rosbags": "bag", "fastapi": "review", "uvicorn": "review", "ray": "ray", "scikit-fuzzy": "test",
            "ultralytics": None}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _say(*lines: str) -> None:
    print("\n".join(lines), flush=True)  # the transcript, shown with pytest -s


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, tomatovision script, env, work folder) of a scratch venv holding the wheel's tomatovision."""
    tmp = tmp_path_factory.mktemp("install")
    purelib = Path(sysconfig.get_paths()["purelib"])
    for need in ("pip", "setuptools"):
        if not (purelib / need).is_dir():
            pytest.fail(f"the install test needs {need} in {purelib} (make install puts it there)")
    src = tmp / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", ".*", "_data")
    src.mkdir()
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=ignore)
        else:
            shutil.copy(REPO / name, src / name)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("TOMATOVISION_", "PYTHON", "YOLO_")) and k not in ("XDG_CACHE_HOME", "VIRTUAL_ENV")}
    env.update(HOME=str(tmp / "home"), MPLBACKEND="Agg", RAY_USAGE_STATS_ENABLED="0", OPENBLAS_NUM_THREADS="1",
               PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1")

    def sh(*cmd, **kw):
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, **kw)
        if r.returncode:
            pytest.fail(f"{' '.join(map(str, cmd))} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
        return r

    sh(sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation", "-q", "-w",
       str(tmp / "wheel"))
    wheel = next((tmp / "wheel").glob("tomatovision-*.whl"))
    venv = tmp / "venv"
    sh(sys.executable, "-m", "venv", "--without-pip", str(venv))
    site = Path(sh(str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])")
                .stdout.strip())
    # .venv's packages, appended after the venv's own; its __editable__ .pth is not run (a .pth line only adds a
    # folder), so tomatovision is the wheel's
    (site / "_locked_deps.pth").write_text(f"{purelib}\n")
    sh(str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps", "--ignore-installed",
       "--no-compile", str(wheel))
    work = tmp / "work"
    work.mkdir()
    _say(f"\n$ pip wheel . --no-deps --no-build-isolation  ->  {wheel.name} ({wheel.stat().st_size / 1e6:.1f} MB)",
         f"$ pip install {wheel.name}  (scratch venv {venv})")
    return venv / "bin" / "python", venv / "bin" / "tomatovision", env, work, wheel


def _tv(installed, *args, ok: bool = True, extra_env: dict | None = None):
    _, exe, env, work, _ = installed
    r = subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=work, env={**env, **(extra_env or {})},
                       timeout=120)
    out = (r.stdout + r.stderr).strip()
    _say(f"$ tomatovision {' '.join(args)}   # exit {r.returncode}", *out.splitlines()[:12])
    assert "Traceback" not in out, out
    assert (r.returncode == 0) == ok, out
    return out


def test_the_wheel_copy_is_imported(installed):
    python, _, env, work, _ = installed
    code = ("import tomatovision, tomatovision.paths as p; "
            "print(tomatovision.__file__); print(p.checkout()); print(p.resource('datasets')); print(p.cache_root()); "
            "from importlib.metadata import version; print(version('tomatovision'))")
    r = subprocess.run([str(python), "-c", code], capture_output=True, text=True, cwd=work, env=env)
    assert r.returncode == 0, r.stderr
    file, checkout, datasets, cache, version = r.stdout.split("\n")[:5]
    _say(f"tomatovision.__file__ = {file}", f"cards: {datasets}", f"cache: {cache}")
    venv = python.parent.parent
    assert Path(file).is_relative_to(venv), file
    assert checkout == "None" and version == tomatovision.__version__  # pyproject's version is __version__
    assert Path(datasets) == Path(file).parent / "_data" / "datasets"
    assert Path(cache) == Path(env["HOME"]) / ".cache" / "tomatovision"


def test_version(installed):
    out = _tv(installed, "--version")
    assert out == f"tomatovision, version {tomatovision.__version__}"


def test_cards_found_and_built_in_the_user_cache(installed):
    _, _, env, _, _ = installed
    out = _tv(installed, "dataset", "path", "tomato-synth-ci")
    assert Path(out) == Path(env["HOME"]) / ".cache" / "tomatovision" / "datasets" / "tomato-synth-ci"
    out = _tv(installed, "dataset", "path", "tomato-synth-nope", ok=False)
    assert "no dataset card named 'tomato-synth-nope'" in out and "'tomato-synth-v1'" in out
    out = _tv(installed, "dataset", "path", "tomato-synth-ci", extra_env={"TOMATOVISION_CACHE": "/srv/cache"})
    assert out == "/srv/cache/tomato-synth-ci"


def _block(out: str, model: str) -> list[str]:
    """The classes / weights / status lines ``models list`` prints under ``model``."""
    return [s.strip() for s in out.split(f"\n{model}\n")[1].split("\n")[:3]]


def test_models_find_the_packaged_weights(installed):
    out = _tv(installed, "models", "list")
    for model in ("faster-rcnn", "stem-seg", "unet-seg", "two-stage"):
        assert _block(out, model)[2] == "status:  ready", (model, _block(out, model))
    manifest = json.loads((REPO / "weights" / "manifest.json").read_text())["weights"]
    default = next(e for e in manifest if e["model"] == "faster-rcnn" and e.get("default"))
    assert f"weights: {default['file']}" in out


def test_missing_weights_say_how_to_get_them(installed, tmp_path):
    (tmp_path / "manifest.json").write_bytes((REPO / "weights" / "manifest.json").read_bytes())  # no .pt files
    out = _tv(installed, "models", "list", extra_env={"TOMATOVISION_WEIGHTS": str(tmp_path)})
    status = _block(out, "faster-rcnn")[2]
    assert status.startswith(f"status:  weights file missing: {tmp_path}/"), status
    assert "reinstall tomatovision" in status and "TOMATOVISION_WEIGHTS" in status and "make" not in status
    python, _, env, work, _ = installed
    code = "from tomatovision.models import weights as W\ntry:\n W.writable_dir()\nexcept W.WeightsError as e: print(e)"
    r = subprocess.run([str(python), "-c", code], capture_output=True, text=True, cwd=work, env=env)
    assert "read-only" in r.stdout and "TOMATOVISION_WEIGHTS=DIR" in r.stdout, r.stdout + r.stderr


def test_default_config_and_suites_found(installed):
    out = _tv(installed, "evaluate", "all", "--no-progress", ok=False)  # the default config: data tomato-synth-v1
    assert "dataset 'tomato-synth-v1' is not built; run 'tomatovision dataset build tomato-synth-v1'" in out
    out = _tv(installed, "regress", "ci", ok=False)  # the shipped suite by name
    assert "dataset 'tomato-synth-ci' is not built" in out


def test_evaluate_all_from_the_wheel(installed):
    _, _, env, work, _ = installed
    out = _tv(installed, "dataset", "build", "tomato-real-v1")  # from the packaged test copy
    assert "/.cache/tomatovision/datasets/tomato-real-v1 (built)" in out
    (work / "mini.toml").write_text('data = "tomato-real-v1"\nresamples = 10\nworkers = 1\n[models]\n'
                                    '[real]\nmodels = ["cr-threshold"]\nresamples = 10\ngallery = 0\n'
                                    '[estimators]\nmasks = []\n[control]\n')
    _tv(installed, "evaluate", "all", "--config", "mini.toml", "--run-id", "r1", "--no-progress")
    doc = json.loads((work / "reports" / "r1" / "metrics.json").read_text())
    assert doc["run"]["config_file"] == "mini.toml" and doc["run"]["version"] == tomatovision.__version__
    assert "cr-threshold" in json.dumps(doc["real"])
    assert (work / "reports" / "r1" / "index.html").is_file()


def test_wheel_holds_every_shipped_file(installed):
    wheel = installed[4]
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = [p for d in ("datasets", "eval", "weights") for p in (REPO / d).rglob("*")
               if p.is_file() and "__pycache__" not in p.parts and not p.name.startswith(".")]
    missing = [str(p.relative_to(REPO)) for p in shipped if f"tomatovision/_data/{p.relative_to(REPO)}" not in names]
    assert not missing, missing
    assert any(n.startswith("tomatovision/review/static/") for n in names)
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]


# ---- pyproject: ranges, extras, declared imports (no wheel needed) ------------------------------------------------

def test_checkout_paths_unchanged():
    assert paths.checkout() == REPO
    assert paths.resource("datasets") == REPO / "datasets"
    assert paths.cache_root() == REPO / ".cache"


def test_ranges_not_pins_and_the_lock_satisfies_them():
    proj = PYPROJECT["project"]
    assert proj["requires-python"] == ">=3.11"
    lock = read_lock(REPO / "requirements" / "lock.txt")
    for spec in proj["dependencies"]:
        req = Requirement(spec)
        assert not any(s.operator in ("==", "===") for s in req.specifier), f"exact pin in pyproject: {spec}"
        assert _norm(req.name) in lock, f"{req.name} is not in requirements/lock.txt"
        assert req.specifier.contains(lock[_norm(req.name)], prereleases=True), (spec, lock[_norm(req.name)])
    extras = proj["optional-dependencies"]
    assert {"test", "bag", "review", "ray", "yolo", "all"} <= set(extras)
    for name, specs in extras.items():
        assert not [s for s in specs if "==" in s], f"exact pin in extra {name}: {specs}"
    assert Requirement(extras["all"][0]).extras == {"bag", "ray", "review"}


def test_every_import_is_declared():
    declared = {_norm(Requirement(s).name) for s in PYPROJECT["project"]["dependencies"]}
    extras = {_norm(Requirement(s).name): name for name, specs in PYPROJECT["project"]["optional-dependencies"].items()
              for s in specs}
    dists = packages_distributions()
    problems = []
    for f in sorted((REPO / "tomatovision").rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module else []
            for m in mods:
                top = m.split(".")[0]
                if top in sys.stdlib_module_names or top == "tomatovision":
                    continue
                for dist in map(_norm, dists.get(top, [top])):
                    if dist in declared:
                        continue
                    if dist in OPTIONAL and (OPTIONAL[dist] is None or extras.get(dist) == OPTIONAL[dist]):
                        continue
                    problems.append(f"{f.relative_to(REPO)}: imports {top} ({dist}): not a dependency")
    assert not problems, "\n".join(sorted(set(problems)))
