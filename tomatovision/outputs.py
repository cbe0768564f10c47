"""Output folders that are written whole or not at all, never over a user's files.

``atomic_dir(out)`` checks ``out`` before any work (an existing non-empty folder needs ``overwrite``, which
replaces it whole; an output inside an input, or an input inside the output, is refused; the parent must be
writable), yields a temporary folder beside it, and renames that into place when the block succeeds. An
interrupted or failed run leaves no half folder and no mixture of two runs.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path


class OutputError(ValueError):
    """An output path that cannot be used: names the path and why."""


class OutputExists(OutputError, FileExistsError):
    """The output folder exists and is not empty (and ``overwrite`` was not given)."""


def _inside(a: Path, b: Path) -> bool:
    return a == b or b in a.parents


def check_out_dir(out: str | Path, overwrite: bool = False, inputs: tuple = ()) -> Path:
    """The absolute output folder, after the checks of ``atomic_dir`` (OutputError otherwise)."""
    out = Path(out).absolute()
    real = Path(os.path.realpath(out))
    for i in inputs:
        src = Path(os.path.realpath(i))
        if _inside(real, src) or _inside(src, real):
            raise OutputError(f"{out}: the output folder overlaps the input {i}; choose a folder outside it")
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise OutputExists(f"{out}: folder exists and is not empty; refusing to write into it "
                          f"(--overwrite replaces it whole)")
    parent = out if out.is_dir() else out.parent
    while not parent.exists() and not parent.is_symlink():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{out}: {parent} is a file, not a folder: the output cannot be made under it")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: cannot write in {parent} (permission denied)")
    try:  # a real write: a read-only file system (or root's bypassed permission bits) shows here, before any work
        fd, probe = tempfile.mkstemp(prefix=".tomatovision-write-test-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(f"{out}: cannot write in {parent} ({e.strerror})") from None
    return out


def shared_mkdtemp(prefix: str, parent: Path) -> Path:
    """A temporary folder whose mode follows the umask (0755 under umask 022), not mkdtemp's 0700."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # mkdtemp's 0700 would make a shared output unreadable
    return tmp


@contextmanager
def atomic_dir(out: str | Path, overwrite: bool = False, inputs: tuple = ()):
    """Yield a temporary folder that becomes ``out`` when the block succeeds (see the module doc)."""
    out = check_out_dir(out, overwrite, inputs)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = shared_mkdtemp(f".{out.name}.partial-", out.parent)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if out.exists():
        if any(out.iterdir()):
            old = shared_mkdtemp(f".{out.name}.old-", out.parent)
            os.replace(out, old / "x")
        else:
            out.rmdir()
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path``: temporary file in the same folder, fsync, os.replace, fsync of the folder.

    The new file keeps the old one's permission bits (a shared dataset stays readable by the lab); a file that
    did not exist gets 0666 less the umask, as open() would give it."""
    path = Path(path)
    if path.exists():
        mode = path.stat().st_mode & 0o777
    else:  # a new file gets the usual permissions (mkstemp's are 0600)
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # the rename itself survives a crash only once the folder is on disk
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
