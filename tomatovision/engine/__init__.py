"""One evaluation engine for every stage: evaluators with a ``reset / process / merge / result`` life cycle,
driven over a job's items (frames or control trials) serially, in local processes or as Ray tasks
(:func:`execute`), returning :class:`Result` objects (``save()``, ``plot()``, ``__str__``, ``metrics``)."""
from .base import Evaluator, Result, flatten, jsonable
from .execute import ENGINES, Job, chunks, execute

__all__ = ["ENGINES", "Evaluator", "Job", "Result", "chunks", "execute", "flatten", "jsonable"]
