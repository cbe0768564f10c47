"""The typed run configuration: unknown keys at any level and unknown names are errors naming the file and the
field, before any stage runs; the default config validates; updated() re-validates."""
import pytest
from click.testing import CliRunner

from tomatovision.cli import main
from tomatovision.config import RunConfig, ValidationError
from tomatovision.pipeline import ConfigError, load_config


def test_default_config_is_valid_and_typed():
    cfg = load_config()
    assert isinstance(cfg, RunConfig) and cfg.engine == "local" and cfg.workers >= 1
    assert cfg.stages() == ["models", "real", "estimators", "control"]
    assert cfg.real.data == "tomato-real-v1" and "faster-rcnn" in cfg.real.models
    assert "sweep-3d" in cfg.estimators.approach.methods and cfg.control.trials >= 1


@pytest.mark.parametrize("text, field, what", [
    ('[estimators]\nmasks = ["gt"]\nposition = { methods = ["cap-mean"], regoins = ["mask"] }\n',
     "estimators.position.regoins", "unknown key"),
    ('[control]\ncontrollers = ["hvsc-fuzy"]\n', "control.controllers", "unknown controller 'hvsc-fuzy'"),
    ('[models]\nsegmentation = ["yolo-segg"]\n', "models.segmentation", "unknown model 'yolo-segg'"),
    ('[estimators]\nmasks = ["gt", "nope"]\n', "estimators.masks", "unknown mask source 'nope'"),
    ('workers = 0\n', "workers", "greater than or equal to 1"),
    ('engine = "spark"\n', "engine", "'local' or 'ray'"),
    ('[control]\ncontrollers = ["pbvs"]\nmode = "slow"\n', "control.mode", "'fast' or 'render'"),
    ('[real]\nmodels = ["faster-rcnnn"]\n', "real.models", "unknown model 'faster-rcnnn'"),
    ('[real]\nmodels = ["faster-rcnn"]\nresamples = 1\n', "real.resamples", "greater than or equal to 10"),
])
def test_bad_config_names_the_file_and_the_field(tmp_path, text, field, what):
    bad = tmp_path / "c.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_config(bad)
    assert f"c.toml: {field}: " in str(e.value) and what in str(e.value)
    res = CliRunner().invoke(main, ["evaluate", "all", "--config", str(bad), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and field in res.output
    assert not (tmp_path / "r").exists()  # refused before anything is written


def test_updated_revalidates():
    cfg = load_config()
    new = cfg.updated(workers=3, engine="ray")
    assert new.workers == 3 and new.engine == "ray" and new.data == cfg.data and cfg.engine == "local"
    with pytest.raises(ValidationError, match="workers"):
        cfg.updated(workers=-1)
    with pytest.raises(ValidationError, match="unknown controller"):
        cfg.updated(control={"controllers": ["nope"]})


def test_address_needs_the_ray_engine(tmp_path):
    res = CliRunner().invoke(main, ["evaluate", "all", "--address", "auto", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "--engine ray" in res.output


def test_the_engines_are_named_once():
    """The config's engine field, the command line's --engine and the executor take their names from
    ``engine.options.ENGINES``."""
    import typing

    from tomatovision.cli.run import evaluate_all_cmd
    from tomatovision.config import RunConfig
    import importlib
    from tomatovision.engine.options import ENGINES

    assert typing.get_args(RunConfig.model_fields["engine"].annotation) == ENGINES
    assert importlib.import_module("tomatovision.engine.execute").ENGINES is ENGINES
    engine_opt = next(p for p in evaluate_all_cmd.params if p.name == "engine")
    assert tuple(engine_opt.type.choices) == ENGINES


def test_the_match_modes_and_the_default_threshold_are_named_once():
    """--match-by's choices and the default score threshold live in engine.options; the predictions file and
    the weights manifest take them from there."""
    from tomatovision.engine import options
    from tomatovision.models import predictions, weights

    assert predictions.MATCH_BY is options.MATCH_BY
    assert predictions.DEFAULT_THRESHOLD == weights.DEFAULT_SCORE_THRESHOLD == options.DEFAULT_SCORE_THRESHOLD
