"""The software and machine a number was computed with: the lock file (requirements/lock.txt, ``make lock``),
whether the installed packages match it, and the CPU facts that move floating-point bits (SIMD, BLAS kernel)."""
from __future__ import annotations

import copy
import os
import platform
import re
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from .paths import REPO, file_sha256

LOCK = REPO / "requirements" / "lock.txt"
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)")


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: Path = LOCK) -> dict[str, str]:
    """``name -> version`` of every pin in a lock file (names normalised as pip does)."""
    return {_norm(m[1]): m[2] for line in path.read_text().splitlines() if (m := _PIN.match(line.strip()))}


@lru_cache(maxsize=4)
def lock_record(path: Path = LOCK) -> dict:
    """The lock file's sha256 and the installed packages that differ from it (version, or missing); read once
    per process (every run() records it)."""
    if not path.is_file():
        return {"lock_file": str(path), "error": "no lock file"}
    pins = read_lock(path)
    installed = {_norm(d.metadata["Name"]): d.version for d in metadata.distributions() if d.metadata["Name"]}
    differs = [f"{n} {installed.get(n, 'missing')} (lock {v})" for n, v in sorted(pins.items())
               if installed.get(n) != v]
    return {"lock_file": str(path.relative_to(REPO) if path.is_relative_to(REPO) else path),
            "lock_sha256": file_sha256(path), "matches_lock": not differs,
            "differs": differs}


@lru_cache(maxsize=1)
def machine_record() -> dict:
    """CPU facts that change the last bits of floats: NumPy's SIMD targets, OpenBLAS's kernel, OpenCV's
    dispatch, and the environment variables that override them."""
    out = {"platform": platform.platform(), "machine": platform.machine(), "cpu_count": os.cpu_count()}
    try:
        from numpy._core import _multiarray_umath as mu

        out["numpy_simd"] = [t for t in mu.__cpu_dispatch__ if mu.__cpu_features__.get(t)]
    except Exception:  # noqa: BLE001 - facts for the record, never fatal
        pass
    try:
        from threadpoolctl import threadpool_info

        out["blas"] = [{k: i.get(k) for k in ("internal_api", "architecture", "version", "num_threads")}
                       for i in threadpool_info() if i.get("user_api") == "blas"]
    except Exception:  # noqa: BLE001
        pass
    env = {k: os.environ[k] for k in ("OPENCV_CPU_DISABLE", "NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE",
                                      "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS") if k in os.environ}
    if env:
        out["environment"] = env
    return out


def environment_record() -> dict:
    """The record of metrics.json's ``environment``: lock and machine (copies: callers may extend them)."""
    return copy.deepcopy({**lock_record(), "machine": machine_record()})
