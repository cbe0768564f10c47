"""``tomatovision evaluate approach|pose|position`` through click's CliRunner."""
import json
import sys

import pytest
from click.testing import CliRunner

from tomatovision.cli import main

from . import small_dataset


@pytest.fixture(scope="module")
def ds_path(tmp_path_factory):
    return small_dataset(tmp_path_factory)


def invoke(*args):
    return CliRunner().invoke(main, ["evaluate", *args], catch_exceptions=False)


def test_three_commands_write_their_outputs(ds_path, tmp_path):
    common = ["--data", str(ds_path), "--split", "all", "--resamples", "200", "--no-progress"]
    r = invoke("approach", *common, "--out", str(tmp_path / "a"))
    assert r.exit_code == 0, r.output
    assert "paper Table 2" in r.output and "wrote metrics.json" in r.output
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert m["split"] == "all" and m["n_frames"] == 4 and (tmp_path / "a" / "confusion.png").is_file()
    r = invoke("pose", *common, "--theta-modes", "metric,eq7", "--out", str(tmp_path / "p"), "--no-plots")
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "p" / "metrics.json").read_text())
    assert set(m["modes"]) == {"metric", "eq7"} and not list((tmp_path / "p").glob("*.png"))
    r = invoke("position", *common, "--methods", "bbox-mean", "--regions", "mask", "--limit", "2",
               "--out", str(tmp_path / "q"))
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "q" / "metrics.json").read_text())
    assert list(m["methods"]) == ["bbox-mean/mask"] and m["n_frames"] == 2
    assert (tmp_path / "q" / "per_fruit.csv").read_text().count("\n") == m["protocol"]["n_scored"] + 1


def test_bad_arguments_are_clean_errors(ds_path, tmp_path):
    r = invoke("approach", "--data", str(ds_path), "--methods", "ellipse,nope", "--out", str(tmp_path))
    assert r.exit_code == 2 and "nope" in r.output
    r = invoke("approach", "--data", str(ds_path), "--split", "nosuch", "--out", str(tmp_path))
    assert r.exit_code == 1 and "no image in split 'nosuch'" in r.output
    r = invoke("approach", "--data", str(tmp_path / "missing"), "--out", str(tmp_path))
    assert r.exit_code == 1 and "Error" in r.output


def test_masks_model_without_a_model_zoo_is_a_usage_error(ds_path, tmp_path, monkeypatch):
    import tomatovision

    monkeypatch.setitem(sys.modules, "tomatovision.models", None)  # import now raises ImportError
    monkeypatch.delattr(tomatovision, "models", raising=False)
    r = invoke("approach", "--data", str(ds_path), "--split", "all", "--masks", "some-model", "--out", str(tmp_path))
    assert r.exit_code == 2 and "tomatovision.models" in r.output and "--masks gt" in r.output
