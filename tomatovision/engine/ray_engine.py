"""Ray as the engine (``--engine ray [--address ADDR]``): the job is put once in Ray's object store and each chunk
of items is one task; the chunks' evaluator states come back and are merged in order (engine.execute).

Ray is an optional extra (``pip install 'tomatovision[ray]'``). What a task receives: a reference to the job
(the dataset's index, the evaluators' configuration, the model and its weights, or the trial config) and its
item range; frames are read by each task from the dataset's path, so on a cluster that path must be on storage
every node sees (docs/scale.md).
"""
from __future__ import annotations

import math
from contextlib import contextmanager


class RayUnavailable(RuntimeError):
    """Ray is not installed, or the cluster at ``--address`` cannot be joined (a clear message, no traceback)."""


def _ray():
    import os

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # offline: Ray never reports usage anywhere
    try:
        import ray
    except ImportError:
        raise RayUnavailable("--engine ray needs Ray: pip install 'tomatovision[ray]' (or use --engine local)") from None
    return ray


def reachable(address: str, timeout_s: float = 3.0) -> None:
    """A ``host:port`` or ``ray://host:port`` address must accept a TCP connection within ``timeout_s``
    (RayUnavailable otherwise): Ray's own connection retries can wait minutes on an address that is wrong.
    ``auto`` and other forms are left to Ray."""
    import socket

    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as e:
        raise RayUnavailable(f"--address {address}: nothing answers at {host}:{port} ({e.strerror or e}); start the "
                             f"cluster ('ray start --head') or check the address, or run with --engine local") from None


def connect(address: str | None = None, workers: int = 1) -> bool:
    """Initialise Ray unless it already is: ``address`` ("auto", "ray://host:10001", "host:6379") joins a cluster,
    None starts a local one with ``workers`` CPUs. Returns whether this call started it (and should stop it)."""
    ray = _ray()
    if ray.is_initialized():
        return False
    kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
    if address:
        reachable(address)
        try:
            ray.init(address=address, **kw)
        except KeyboardInterrupt:
            raise
        except Exception as e:  # ConnectionError, TimeoutError, AuthenticationError, ValueError...
            first = (str(e).strip().splitlines() or [type(e).__name__])[0][:300]
            raise RayUnavailable(f"--address {address}: cannot join the Ray cluster ({type(e).__name__}: {first}); "
                                 f"check the address with 'ray status' on the head node, or run with --engine "
                                 f"local") from None
    else:
        ray.init(num_cpus=max(1, int(workers)), **kw)
    return True


@contextmanager
def session(engine: str = "ray", address: str | None = None, workers: int = 1):
    """One Ray connection around a block (:func:`connect`, then a shutdown if this call started Ray); nothing
    for ``engine`` "local". Runs inside reuse it, so a whole run or a control sweep starts Ray once."""
    started = engine == "ray" and connect(address, workers)
    try:
        yield
    finally:
        if started:
            _ray().shutdown()


def map_chunks(job, n: int, *, workers: int = 1, address: str | None = None, chunk_size: int | None = None):
    """Run ``job``'s items as Ray tasks; returns the per-chunk ``(evaluators, clock)`` in item order and the
    EngineInfo."""
    from tqdm import tqdm

    from .job import EngineInfo, chunks, run_chunk

    ray = _ray()
    with session("ray", address, workers):
        cpus = int(ray.cluster_resources().get("CPU", 1))
        size = int(chunk_size) if chunk_size else max(1, math.ceil(n / (4 * cpus)))
        bounds = chunks(n, math.ceil(n / size))
        task = ray.remote(num_cpus=1, max_retries=2)(run_chunk)
        ref = ray.put(job)
        futures = [task.remote(ref, b) for b in bounds]
        index = {f: i for i, f in enumerate(futures)}
        parts: list = [None] * len(futures)
        pending = list(futures)
        with tqdm(total=n, desc="ray", unit="item", disable=not getattr(job, "progress", False)) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for f in done:
                    i = index[f]
                    parts[i] = ray.get(f)
                    bar.update(bounds[i][1] - bounds[i][0])
        return parts, EngineInfo("ray", cpus, len(bounds), address)
