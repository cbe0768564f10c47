"""What a report's sections need to know about the run: the dataset argument, the split, whether it is synthetic."""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

from . import steps


@dataclass(frozen=True)
class Ctx:
    data: str = "DATA"  # the run's dataset as the user named it (a card or a folder)
    split: str = "test"
    synthetic: bool = False  # made by tomatovision synth: more frames can be generated

    def more_frames(self, per_frame: float | None):
        """``more(n)`` for a Row: where about n more observations (``per_frame`` per frame) come from."""
        return partial(steps.more_frames, self.data, self.split, self.synthetic, per_frame)


def run_context(run: dict) -> Ctx:
    """The Ctx of a run record (tomatovision.pipeline.evaluate_all's ``run``)."""
    ds = run.get("dataset") or {}
    data = (run.get("config") or {}).get("data") or ds.get("name") or "DATA"
    # the generator's mark in annotations.json's info, as provenance recorded it (data.provenance)
    return Ctx(str(data), str(run.get("split") or "test"), ds.get("generator") == "tomatovision.synth")
