"""Build-time inclusion of what the project ships outside the package: a wheel gets copies of datasets/ (cards,
fingerprints, the real test photos), eval/ (configs, suites, baselines) and weights/ (checkpoints, manifest) as
``tomatovision/_data/`` (found by tomatovision.paths.resource). An editable install uses the checkout's own
folders. Everything else is in pyproject.toml."""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
SHIPPED = ("datasets", "eval", "weights")


class BuildWithData(build_py):
    """build_py, then the shipped folders copied into the built package."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        for rel in SHIPPED:
            src, dst = HERE / rel, Path(self.build_lib) / "tomatovision" / "_data" / rel
            if not src.is_dir():
                raise SystemExit(f"setup.py: {src} is missing: build from a full checkout or its sdist")
            if dst.exists():
                shutil.rmtree(dst)
            shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", ".*"))


setup(cmdclass={"build_py": BuildWithData})
