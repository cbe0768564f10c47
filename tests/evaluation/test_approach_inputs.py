"""evaluate approach on datasets it cannot score errors clearly; sweep-3d uses the dataset's label protocol."""

import pytest
from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.data import DatasetError
from tomatovision.evaluation import ApproachEvaluator, evaluate_approach
from tomatovision.evaluation import approach as approach_eval


def _edit(ds, fn):
    doc = ds.doc()
    fn(doc)
    ds.write_doc(doc)
    return ds.root


def _no_peduncle_class(doc):
    ped = {c["id"] for c in doc["categories"] if c["name"] == "peduncle"}
    doc["categories"] = [c for c in doc["categories"] if c["id"] not in ped]
    doc["annotations"] = [a for a in doc["annotations"] if a["category_id"] not in ped]


def _no_peduncle_instances(doc):
    ped = {c["id"] for c in doc["categories"] if c["name"] == "peduncle"}
    doc["annotations"] = [a for a in doc["annotations"] if a["category_id"] not in ped]


def _all_blocked(doc):
    for a in doc["annotations"]:
        if "fruit_3d" in a:
            a["fruit_3d"]["approach"] = "blocked"


@pytest.mark.parametrize("edit, field, words", [
    (_no_peduncle_class, "categories", "'peduncle'"),
    (_no_peduncle_instances, "category_id", "peduncle instance"),
    (_all_blocked, "fruit_3d.approach", "no fruit has an approach label"),
])
def test_nothing_to_score_names_the_file_and_what_is_missing(tiny_dataset, tmp_path, edit, field, words):
    root = _edit(tiny_dataset(), edit)
    with pytest.raises(DatasetError) as e:
        evaluate_approach(root, split=None, out=None, n_resamples=100)
    assert e.value.file.endswith("annotations.json") and field in e.value.field and words in e.value.message
    r = CliRunner().invoke(main, ["evaluate", "approach", "--data", str(root), "--split", "all", "--out",
                                  str(tmp_path / "out"), "--no-plots", "--no-progress"])
    assert r.exit_code == 1, r.output
    assert "annotations.json" in r.output and words in r.output and "scored 0 of 0" not in r.output


def test_the_dataset_label_protocol_reaches_sweep_3d(tiny_dataset, monkeypatch):
    ds = tiny_dataset()
    root = _edit(ds, lambda d: d["info"].update(label_protocol={"ee_radius_m": 0.025, "sweep_length_m": 0.4}))
    seen = []
    real = approach_eval._sweep_api

    def spy():
        classify, observe = real()

        def wrapped(*a, **kw):
            seen.append((kw["radius"], kw["length"]))
            return classify(*a, **kw)

        return wrapped, observe

    monkeypatch.setattr(approach_eval, "_sweep_api", spy)
    res = evaluate_approach(root, split=None, out=None, n_resamples=100, methods=["sweep-3d"])
    assert seen and set(seen) == {(0.025, 0.4)}
    assert res.metrics["protocol"]["label_protocol"] == {"ee_radius_m": 0.025, "sweep_length_m": 0.4}
    # without info.label_protocol: the defaults; an explicit protocol wins over the dataset's
    ev = ApproachEvaluator(["sweep-3d"], label_protocol={"ee_radius_m": 0.05})
    assert ev.run_protocol() == {"ee_radius_m": 0.05, "sweep_length_m": 0.25}
    assert ApproachEvaluator(["sweep-3d"]).run_protocol() == {"ee_radius_m": 0.04, "sweep_length_m": 0.25}


@pytest.mark.parametrize("bad", [{"ee_radius_m": "wide"}, {"ee_radius_m": 0.5}, [0.04, 0.25]])
def test_a_bad_label_protocol_is_an_error_naming_the_field(tiny_dataset, tmp_path, bad):
    root = _edit(tiny_dataset(), lambda d: d["info"].update(label_protocol=bad))
    r = CliRunner().invoke(main, ["evaluate", "approach", "--data", str(root), "--split", "all", "--out",
                                  str(tmp_path / "out"), "--no-plots", "--no-progress"])
    assert r.exit_code == 1 and "info.label_protocol" in r.output and "annotations.json" in r.output, r.output


def test_sweep_3d_continues_peduncles_behind_every_fruit_of_the_frame(tiny_dataset, monkeypatch):
    """The evaluator hands continue_behind the frame's fruits (crop mask, centre, radius, crop offset) once per
    frame, and each fruit is placed once for the continuation and the sweep together."""
    import numpy as np

    from tomatovision.data import load
    from tomatovision.estimators import approach_sweep

    calls, placed = [], []
    real_continue, real_place = approach_sweep.continue_behind, approach_sweep.place_fruit

    def spy_continue(obs, ped, fruits, depth, intr, **kw):
        calls.append((ped.shape == depth.shape, fruits))
        return real_continue(obs, ped, fruits, depth, intr, **kw)

    def spy_place(mask, depth, intr):
        placed.append(int(np.asarray(mask).sum()))
        return real_place(mask, depth, intr)

    monkeypatch.setattr(approach_sweep, "continue_behind", spy_continue)
    monkeypatch.setattr(approach_sweep, "place_fruit", spy_place)
    root = tiny_dataset().root
    res = evaluate_approach(root, split=None, out=None, n_resamples=100, methods=["sweep-3d"])
    ds = load(root)
    n_frames, n_labelled = len(ds.images), sum(len(ds[i].fruits) for i in range(len(ds.images)))
    assert len(calls) == n_frames and all(same for same, _ in calls)
    fruits = [f for _, fs in calls for f in fs]
    assert fruits and all(len(f) == 4 and np.isfinite(f[1]).all() and f[2] > 0 for f in fruits)
    assert len(res.per_fruit) <= len(placed) <= n_labelled  # each fruit placed at most once
