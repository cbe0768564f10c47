"""Drive a job's evaluators over its items: serially, in local worker processes, or as Ray tasks.

The items (frames, control trials) are cut in order into contiguous chunks; each chunk is processed by a fresh
copy of the job's evaluators and the copies are merged back in chunk order, so every engine and every chunking
gives exactly the serial result (timings add up the workers' time).
"""
from __future__ import annotations

from .job import EngineInfo, Job, chunks, run_chunk
from .options import ENGINES

__all__ = ["ENGINES", "EngineInfo", "Job", "chunks", "execute", "run_chunk"]

LOCAL_CHUNKS_PER_WORKER = 4  # a few chunks per process, handed out as they finish: uneven items balance


_JOB: tuple[str, Job] | None = None  # a local worker's current job, by token (unpickled once per run)
_POOL: tuple[int, object] | None = None  # the driver's worker pool (workers, Pool), kept between runs


def _local_chunk(task):
    global _JOB
    token, blob, bounds = task
    if _JOB is None or _JOB[0] != token:
        import pickle

        _JOB = (token, pickle.loads(blob))
    return run_chunk(_JOB[1], bounds)


def local_pool(workers: int):
    """The process's pool of ``workers`` forkserver workers, started once and reused by every later run (a pool
    start with its imports costs seconds); a different size replaces it."""
    global _POOL
    if _POOL is not None and _POOL[0] == workers:
        return _POOL[1]
    if _POOL is not None:
        _POOL[1].terminate()
    import atexit

    from ..parallel import pool

    p = pool(workers)
    atexit.register(p.terminate)
    _POOL = (workers, p)
    return p


def execute(job: Job, *, workers: int = 1, engine: str = "local", address: str | None = None,
            chunk_size: int | None = None):
    """Run ``job`` and return ``(evaluators, clock, EngineInfo)``; the evaluators hold the merged state.

    engine "local": ``workers`` forkserver processes taking ``LOCAL_CHUNKS_PER_WORKER`` chunks each as they
    finish (``workers`` 1: in this process).
    engine "ray": chunks of ``chunk_size`` items (default: about four per CPU of the cluster) as Ray tasks on
    the cluster at ``address`` (None: a local Ray with ``workers`` CPUs, or the one already initialised).
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    n = len(job)
    if engine == "local" and (workers <= 1 or n <= 1):
        job.run(0, n)
        return job.evaluators, job.clock, EngineInfo("local", 1, 1)
    if engine == "local":
        import pickle
        import uuid

        bounds = chunks(n, workers * LOCAL_CHUNKS_PER_WORKER)
        # plain pickle, not multiprocessing's: torch's reducers would pass a model's tensors as file descriptors;
        # every task carries the bytes, a worker unpickles them once per run (the token)
        blob, token = pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL), uuid.uuid4().hex
        parts = local_pool(workers).map(_local_chunk, [(token, blob, b) for b in bounds], chunksize=1)
        info = EngineInfo("local", workers, len(bounds))
    else:
        from .ray_engine import map_chunks

        parts, info = map_chunks(job, n, workers=workers, address=address, chunk_size=chunk_size)
    merged, clock = parts[0]
    for evs, c in parts[1:]:
        for e, other in zip(merged, evs):
            e.merge(other)
        for k, v in c.items():
            clock[k] = clock.get(k, 0.0) + v
    for e, orig in zip(merged, job.evaluators):
        e.context = orig.context
        for name in orig.local_only:
            setattr(e, name, getattr(orig, name, None))
    return merged, clock, info
