"""--workers N gives exactly the serial results."""
import pandas as pd

from tomatovision.engine.options import EngineOptions
from tomatovision.evaluation import ApproachEvaluator, PoseEvaluator, PositionEvaluator, run
from tomatovision.synth.generator import generate


def test_parallel_run_equals_serial(tmp_path):
    generate(tmp_path / "ds", 6, seed=5, workers=1, progress=False)

    def evaluators():
        return [ApproachEvaluator(n_resamples=200), PoseEvaluator(("metric", "conjugate"), n_resamples=200),
                PositionEvaluator(("bbox-mean", "cap-mean"), ("mask",), n_resamples=200, noise_floor_samples=500)]

    serial = run(evaluators(), tmp_path / "ds", split=None)
    parallel = run(evaluators(), tmp_path / "ds", split=None, options=EngineOptions(workers=2))
    for a, b in zip(serial, parallel):
        assert len(a.per_fruit) > 0
        pd.testing.assert_frame_equal(a.per_fruit, b.per_fruit)
        assert a.metrics == b.metrics
        assert a.gallery.keys() == b.gallery.keys()
        for k in a.gallery:  # the same worst cases, in the same order
            assert [(g["image_id"], g["fruit_id"]) for g in a.gallery[k]] == \
                   [(g["image_id"], g["fruit_id"]) for g in b.gallery[k]]
