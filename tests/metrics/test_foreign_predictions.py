"""Foreign predictions files (issue 23): matched by image id or by file name, what is not scored counted and
printed, and nothing matched an error that says what the file's ids look like."""
from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.data import DatasetError, load
from tomatovision.engine.frames import predictions_model
from tomatovision.metrics.coco import results_from_instances
from tomatovision.models import get
from tomatovision.models.predictions import PredictionsFile, summary_line

CATS = {1: "fruit", 2: "peduncle", 3: "main_stem", 4: "calyx", 5: "leaf"}


def _p(image_id=1, category_id=1, bbox=(10, 10, 20, 20), score=0.9, **kw):
    return {"image_id": image_id, "category_id": category_id, "bbox": list(bbox), "score": score, **kw}


def _f(name, **kw):
    return {k: v for k, v in _p(**kw).items() if k != "image_id"} | {"file_name": name}


def _write(tmp_path, recs, name="p.json"):
    path = tmp_path / name
    path.write_text(json.dumps(recs))
    return path


@pytest.fixture
def tiny(tiny_dataset):
    return tiny_dataset().root


def _bound(path, root, split=None, **kw):
    whole = load(root, check_images=False)
    return predictions_model(path, whole.split(split), all_images=whole.images, **kw)


def test_file_names_match_by_path_suffix_base_name_and_stem(tiny, tmp_path):
    recs = [_f("rgb/000001.png"), _p(image_id="C:\\export\\rgb\\000002.png"), _f("./000001"),
            _f("/another/machine/rgb/000002.png"), _f("nope.png")]
    m = _bound(_write(tmp_path, recs), tiny, match_by="file_name")
    assert {k: [i for i, _ in v] for k, v in sorted(m.by_image.items())} == {1: [0, 2], 2: [1, 3]}
    assert m.unknown_images == ["nope.png"] and m.foreign_images == 0
    line = summary_line(m.describe())
    assert "5 records" in line and "file names the dataset does not have: 1 (e.g. ['nope.png'])" in line


def test_a_file_name_of_several_images_is_an_error_and_a_longer_path_decides(tmp_path):
    images = [{"id": 1, "file_name": "a/x.png"}, {"id": 2, "file_name": "b/x.png"}]
    with pytest.raises(DatasetError) as e:
        PredictionsFile(_write(tmp_path, [_f("b/x.png"), _f("x.png")]), CATS, match_by="file_name", images=images)
    assert "[1].file_name" in str(e.value) and "matches several images" in str(e.value) and "a/x.png" in str(e.value)
    m = PredictionsFile(_write(tmp_path, [_f("/data/b/x.png"), _f("a/x.png")]), CATS, match_by="file_name",
                        images=images)
    assert sorted(m.image_ids()) == [1, 2] and [i for i, _ in m.by_image[2]] == [0]


def test_match_by_file_name_needs_a_name(tmp_path):
    with pytest.raises(DatasetError, match=r"\[0\]\.file_name.*needs each prediction's file_name"):
        PredictionsFile(_write(tmp_path, [_p()]), CATS, match_by="file_name")
    with pytest.raises(ValueError, match="match_by"):
        PredictionsFile(_write(tmp_path, [_p()]), CATS, match_by="name")


@pytest.mark.parametrize("recs, split, words", [
    ([_p(image_id=0)], None, ("image_id", "[0]", "0-based")),
    ([_p(image_id=1001, file_name="rgb/000001.png"), _p(image_id=1002)], None,
     ("[1001, 1002]", "1001..1002", "the dataset's: 1..2", "another dataset", "records carry file_name",
      "--match-by file_name")),
    ([_p(image_id=77)], None, ("[77]", "keeps no ids", "--match-by file_name")),
    ([_p(image_id=1)], "val", ("other splits", "['train']", "--split")),
])
def test_nothing_matched_says_what_the_ids_look_like(tiny, tmp_path, recs, split, words):
    with pytest.raises(DatasetError) as e:
        _bound(_write(tmp_path, recs), tiny, split)
    assert str(e.value).startswith(str(tmp_path / "p.json"))
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_no_file_name_matched_shows_both_sides(tiny, tmp_path):
    with pytest.raises(DatasetError) as e:
        _bound(_write(tmp_path, [_f("a.jpg"), _f("b.jpg")]), tiny, match_by="file_name")
    assert "file_name" in str(e.value) and "['a.jpg', 'b.jpg']" in str(e.value) and "rgb/000001.png" in str(e.value)


def test_string_image_ids_suggest_matching_by_file_name(tmp_path):
    with pytest.raises(DatasetError, match=r"\[0\]\.image_id.*'000001\.png'.*--match-by file_name"):
        PredictionsFile(_write(tmp_path, [_p(image_id="000001.png")]), CATS)


def test_unknown_categories_are_counted_apart_from_dropped_ones(tiny, tmp_path):
    recs = [_p(), _p(category_id=4), _p(category_id=77), _p(category_id=77)]
    m = _bound(_write(tmp_path, recs), tiny, classes="1=fruit,4=-")
    d = m.describe()
    assert d["skipped_by_category"] == {"4": 1, "77": 2} and d["unknown_categories"] == {"77": 2}
    line = summary_line(d)
    assert "left out by category: 4 (1 record), 77 (2 records, unknown)" in line
    assert "unknown categories: 1 (map them with --classes)" in line
    m = _bound(_write(tmp_path, [_p(), _p(category_id=77)]), tiny)  # default map: the dataset's categories
    assert m.describe()["unknown_categories"] == {"77": 1}
    assert summary_line(get("cr-threshold").describe()) is None


def _model_predictions(root, by):
    """cr-threshold's predictions of the tiny dataset, naming images by id or by (a foreign path of) file name."""
    ds = load(root)
    cat = {v: k for k, v in ds.cat_names.items()}
    model, recs = get("cr-threshold"), []
    for s in ds:
        name = "/elsewhere/" + next(r["file_name"] for r in ds.images if r["id"] == s.image_id).split("/")[-1]
        for r in results_from_instances(s.image_id, model.predict(s.frame), cat):
            recs.append(r if by == "id" else {**{k: v for k, v in r.items() if k != "image_id"}, "file_name": name})
    return recs


def test_matching_by_file_name_scores_as_matching_by_id(tiny, tmp_path):
    out = {}
    for by in ("id", "file_name"):
        path = _write(tmp_path, _model_predictions(tiny, by), f"{by}.json")
        r = CliRunner().invoke(main, ["evaluate", "detection", "--data", str(tiny), "--split", "all",
                                      "--predictions", str(path), "--match-by", by, "--out", str(tmp_path / by),
                                      "--no-plots", "--no-progress"])
        assert r.exit_code == 0, r.output
        assert "predictions file:" in r.output and "the dataset does not have: 0" in r.output
        out[by] = json.loads((tmp_path / by / "metrics.json").read_text())
    assert out["file_name"]["model"]["match_by"] == "file_name"
    for k in ("bbox", "segm", "operating_point"):
        assert out["id"][k] == out["file_name"][k]
    assert out["id"]["operating_point"]["all"]["tp"] > 0


def test_estimator_commands_print_what_was_not_scored(tiny, tmp_path):
    path = _write(tmp_path, [_f("000001.png", bbox=(0, 0, 5, 5)), _f("zzz.png")])
    r = CliRunner().invoke(main, ["evaluate", "approach", "--data", str(tiny), "--split", "all", "--masks", str(path),
                                  "--match-by", "file_name", "--out", str(tmp_path / "o"), "--no-plots",
                                  "--no-progress", "--resamples", "100"])
    assert r.exit_code == 0, r.output
    assert "predictions file: 2 records" in r.output and "file names the dataset does not have: 1" in r.output
    r = CliRunner().invoke(main, ["evaluate", "approach", "--data", str(tiny), "--split", "all", "--match-by",
                                  "file_name", "--out", str(tmp_path / "p")])
    assert r.exit_code == 2 and "--match-by" in r.output and "predictions file" in r.output
