"""Tests of tomatovision.evaluation; ``small_dataset`` builds the shared 4-frame generated dataset."""
from pathlib import Path


def small_dataset(tmp_path_factory, frames: int = 4, seed: int = 1) -> Path:
    """A generated d405 dataset of ``frames`` frames (all splits train/val/test as the generator assigns)."""
    from tomatovision.synth.generator import generate

    out = tmp_path_factory.mktemp("evalds") / "ds"
    generate(out, frames, seed=seed, workers=1, progress=False)
    return out
