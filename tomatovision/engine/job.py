"""A job (the items and the evaluators that process them), its chunks and how a run was executed: shared by the
local driver (:mod:`.execute`) and the Ray driver (:mod:`.ray_engine`)."""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass


class Job(ABC):
    """A unit of work shipped whole to each worker: ``evaluators``, a ``clock`` (seconds per step) and the items.

    Subclasses are dataclasses holding what a worker needs (dataset handle, model, trial config); ``run``
    processes items ``start:stop`` into ``self.evaluators`` and ``self.clock``."""

    evaluators: list
    clock: dict
    progress: bool

    @abstractmethod
    def __len__(self) -> int:
        """Number of items."""

    @abstractmethod
    def run(self, start: int, stop: int) -> None:
        """Process items ``start:stop``."""

    def fresh(self) -> "Job":
        """A copy for one chunk: reset evaluators (the same configuration), a zero clock, no progress bar."""
        import copy

        mine = copy.copy(self)
        mine.evaluators = [copy.copy(e) for e in self.evaluators]  # reset() gives each its own state
        for e in mine.evaluators:
            e.reset()
        mine.clock = {k: 0.0 for k in self.clock}
        mine.progress = False
        return mine


def chunks(n: int, parts: int) -> list[tuple[int, int]]:
    """``[0, n)`` cut in order into ``parts`` contiguous, near-equal, non-empty ranges."""
    parts = max(1, min(int(parts), n))
    edges = [round(i * n / parts) for i in range(parts + 1)]
    return list(zip(edges[:-1], edges[1:]))


def run_chunk(job: Job, bounds: tuple[int, int]):
    """One chunk in a worker (one BLAS / OpenMP thread: the workers are the parallelism)."""
    from threadpoolctl import threadpool_limits

    mine = job.fresh()
    with threadpool_limits(1):
        mine.run(*bounds)
    return mine.evaluators, mine.clock


@dataclass
class EngineInfo:
    """How a run was executed (recorded in timing.json)."""

    engine: str
    workers: int
    chunks: int
    address: str | None = None

    def as_dict(self) -> dict:
        return dict(vars(self))
