"""Where things are, and the one file digest.

``REPO``: the folder above the package (the checkout for an editable install). ``resource`` finds what the
project ships — dataset cards (datasets/), run configs, suites and baselines (eval/), the weights and their
manifest (weights/) — in the checkout, or, for an installed wheel, in the package's own copy
(``tomatovision/_data/``, put there by setup.py at build time). ``cache_root`` is where built datasets and
caches go: <checkout>/.cache, or the user's cache folder for an installed wheel. ``file_sha256`` reads in 1 MiB
chunks.
"""
from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGED = Path(__file__).resolve().parent / "_data"  # the wheel's copy of datasets/, eval/ and weights/


def checkout() -> Path | None:
    """The source checkout the package runs from (an editable install, ``make``), None for an installed wheel."""
    return REPO if (REPO / "pyproject.toml").is_file() and (REPO / "datasets").is_dir() else None


def resource(*parts: str) -> Path:
    """A shipped file or folder (``resource("eval", "configs", "all.toml")``): the checkout's, else the wheel's."""
    return (checkout() or PACKAGED).joinpath(*parts)


def cache_root() -> Path:
    """<checkout>/.cache; for an installed wheel $XDG_CACHE_HOME/tomatovision (default ~/.cache/tomatovision).
    Built datasets go to its datasets/ unless $TOMATOVISION_CACHE names their folder."""
    repo = checkout()
    if repo is not None:
        return repo / ".cache"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "tomatovision"


def file_sha256(path: str | Path) -> str:
    """The hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def is_plain_name(name) -> bool:
    """A name that can only name a file in its own folder (a card, a checkpoint): letters, digits, '.', '_', '-',
    starting with a letter or digit, no '..'."""
    return isinstance(name, str) and PLAIN_NAME.fullmatch(name) is not None and ".." not in name
