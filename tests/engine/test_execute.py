"""The engine: chunking, and every way of cutting a job (serial, local processes, many chunks) gives exactly the
serial result."""
import pandas as pd
import pytest

from tomatovision.engine import chunks, execute
from tomatovision.engine.options import EngineOptions
from tomatovision.evaluation import ApproachEvaluator, PositionEvaluator, run
from tomatovision.evaluation.coco import CocoEvaluator
from tomatovision.models import get
from tomatovision.synth.generator import generate


@pytest.mark.parametrize("n, parts", [(10, 3), (5, 5), (3, 8), (1, 4), (100, 7)])
def test_chunks_cover_in_order_without_empties(n, parts):
    c = chunks(n, parts)
    assert c[0][0] == 0 and c[-1][1] == n and all(a < b for a, b in c)
    assert all(c[i][1] == c[i + 1][0] for i in range(len(c) - 1))
    assert len(c) == min(n, parts)


def test_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="engine must be one of"):
        execute(None, engine="spark")


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("eng") / "ds"
    generate(root, 5, seed=3, workers=1, progress=False)
    return root


def _evs():
    return [CocoEvaluator("segmentation"), ApproachEvaluator(n_resamples=100),
            PositionEvaluator(("bbox-mean",), ("mask",), n_resamples=100, noise_floor_samples=300)]


def test_model_predicts_once_per_frame_for_every_consumer(ds):
    class Counting:
        def __init__(self):
            self.inner, self.calls = get("cr-threshold"), 0
            self.name, self.classes, self.score_threshold = "counting", self.inner.classes, self.inner.score_threshold

        def describe(self):
            return self.inner.describe()

        def predict(self, frame):
            self.calls += 1
            return self.inner.predict(frame)

    m = Counting()
    coco, approach, position = run(_evs(), ds, split=None, masks=m)
    assert m.calls == 5 + 1  # five frames and one warm-up call on a blank frame
    assert coco.metrics["dataset"]["n_images"] == 5 and coco.metrics["latency_ms"]["n"] == 5
    assert approach.metrics["masks"] == "counting" and position.metrics["n_frames"] == 5


def test_local_processes_equal_serial(ds):
    serial = run(_evs(), ds, split=None, masks="cr-threshold")
    local = run(_evs(), ds, split=None, masks="cr-threshold", options=EngineOptions(workers=2))
    for a, b in zip(serial, local):  # latency is a timing (and the workers run one thread each)
        assert {**a.metrics, "latency_ms": None} == {**b.metrics, "latency_ms": None}
    for a, b in zip(serial[1:], local[1:]):
        pd.testing.assert_frame_equal(a.per_fruit, b.per_fruit)
    assert serial[0].predictions == local[0].predictions
