"""--engine ray: a local Ray started by the test (num_cpus=2) gives results identical to a serial run, for the
frame evaluators, ``predict``, control trials, and ``evaluate all`` on a small card (metrics.json equal apart from timings)."""
import json
import os

import pandas as pd
import pytest

from tomatovision.control.episode_factory import TrialConfig
from tomatovision.control.evaluate import run_trials
from tomatovision.engine.options import EngineOptions
from tomatovision.evaluation import ApproachEvaluator, PoseEvaluator, PositionEvaluator, run
from tomatovision.evaluation.coco import CocoEvaluator
from tomatovision.pipeline import evaluate_all, load_config
from tomatovision.synth.generator import generate

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # offline, as tomatovision.engine.ray_engine sets it
ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("ray") / "ds"
    generate(root, 6, seed=11, workers=1, progress=False)
    return root


def _evs():
    return [CocoEvaluator("segmentation"), ApproachEvaluator(n_resamples=100),
            PoseEvaluator(("metric", "conjugate"), n_resamples=100),
            PositionEvaluator(("bbox-mean", "cap-mean"), ("mask", "box"), n_resamples=100, noise_floor_samples=300)]


def test_ray_frames_equal_serial(local_ray, ds):
    serial = run(_evs(), ds, split=None, masks="cr-threshold")
    on_ray = run(_evs(), ds, split=None, masks="cr-threshold", options=EngineOptions("ray"), chunk_size=1)  # six tasks
    assert on_ray[0].timing["engine"]["engine"] == "ray" and on_ray[0].timing["engine"]["chunks"] == 6
    for a, b in zip(serial, on_ray):  # latency is a timing
        assert {**a.metrics, "latency_ms": None} == {**b.metrics, "latency_ms": None}
    for a, b in zip(serial[1:], on_ray[1:]):
        pd.testing.assert_frame_equal(a.per_fruit, b.per_fruit)
        assert [(g["image_id"], g["fruit_id"]) for k in a.gallery for g in a.gallery[k]] == \
               [(g["image_id"], g["fruit_id"]) for k in b.gallery for g in b.gallery[k]]


def test_ray_predict_equals_serial(local_ray, ds):
    """``tomatovision predict --engine ray``: the same fruits, estimates and overlays as a serial run."""
    from tomatovision.predict import Predictor

    (serial,) = run([Predictor()], ds, split=None, masks="cr-threshold")
    (on_ray,) = run([Predictor()], ds, split=None, masks="cr-threshold", options=EngineOptions("ray"),
                          chunk_size=2)
    assert on_ray.timing["engine"]["chunks"] == 3 and serial.fruits and serial.fruits == on_ray.fruits
    assert serial.coco == on_ray.coco and [n for n, _ in serial.overlays] == [n for n, _ in on_ray.overlays]


def test_ray_control_trials_equal_serial(local_ray):
    cfg = TrialConfig("hvsc-fuzzy", mode="fast", perception="oracle")
    serial = run_trials(cfg, "growth-angle", 12, 4)
    assert run_trials(cfg, "growth-angle", 12, 4, options=EngineOptions("ray")) == serial


def test_evaluate_all_on_ray_equals_serial(local_ray, tmp_path):
    """On the CI card (tomato-synth-ci, test split): models, estimators on ground-truth and model masks, control."""
    from tomatovision.synth.cards import build_card

    build_card("tomato-synth-ci", progress=False)
    cfg = load_config().updated(
        data="tomato-synth-ci", split="test", workers=1, resamples=100, models={"segmentation": ["cr-threshold"]},
        estimators={"masks": ["gt", "cr-threshold"], "approach": {"methods": ["ellipse", "sweep-3d"]},
                    "pose": {"theta_modes": ["conjugate"]},
                    "position": {"methods": ["bbox-mean", "cap-mean"], "regions": ["mask", "box"]}},
        control={"controllers": ["hvsc-fuzzy", "l2va"], "perception": ["oracle"], "trials": 8}, real=None)
    _, serial, e1 = evaluate_all(cfg, tmp_path, "serial", progress=False)
    _, on_ray, e2 = evaluate_all(cfg.updated(engine="ray", workers=2), tmp_path, "ray", progress=False)
    assert e1 == e2 == {}

    def strip(d):  # timings, wall clocks, the run record and the engine's own description differ
        if isinstance(d, dict):
            return {k: strip(v) for k, v in d.items() if k not in ("timing", "seconds", "wall_s", "episodes_per_min",
                                                                   "latency_ms", "environment", "run")}
        return [strip(v) for v in d] if isinstance(d, list) else d

    assert json.dumps(strip(serial), sort_keys=True) == json.dumps(strip(on_ray), sort_keys=True)
    assert on_ray["estimators"]["gt"]["approach"]["timing"]["engine"]["engine"] == "ray"
