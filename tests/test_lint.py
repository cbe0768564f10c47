"""The linter: ``ruff check`` with the project's rules (``[tool.ruff]`` in pyproject.toml) finds nothing."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tomatovision.paths import REPO


def test_ruff_finds_nothing():
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent))
    if ruff is None:
        pytest.fail("ruff is not installed next to this Python (it is in requirements/lock.txt: make install)")
    r = subprocess.run([ruff, "check", "--no-cache", "tomatovision", "tests"], cwd=REPO, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
