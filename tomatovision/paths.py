"""Where the repository is, and the one file digest: ``REPO`` (the checkout the package runs from: datasets/,
weights/, eval/, requirements/, .cache/) and ``file_sha256`` (read in 1 MiB chunks)."""
from __future__ import annotations

import hashlib
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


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
