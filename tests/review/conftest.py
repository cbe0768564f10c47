"""The review tests' frames: two generator frames (seed 1), generated once for every review test module."""
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def synth_dir(tmp_path_factory) -> Path:
    """Read-only: a test that writes copies it first."""
    from tomatovision.synth.generator import generate

    out = tmp_path_factory.mktemp("review") / "ds"
    generate(out, 2, seed=1, workers=1, progress=False)
    return out
