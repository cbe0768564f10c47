"""Every command and option of the CLI says what it does (issue: options without help, cut short help)."""
from __future__ import annotations

import click
from click.testing import CliRunner

from tomatovision.cli import main


def _commands(group: click.Group, prefix=("tomatovision",)):
    ctx = click.Context(group)
    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        yield prefix + (name,), cmd
        if isinstance(cmd, click.Group):
            yield from _commands(cmd, prefix + (name,))


def test_every_option_has_help_and_every_command_a_whole_short_help():
    missing, short = [], []
    for path, cmd in _commands(main):
        sh = cmd.get_short_help_str(limit=120)
        if not sh or sh.endswith(("e.g.", "(e.g.", "i.e.")) or (sh.endswith("...") and len(sh) < 40):
            short.append(f"{' '.join(path)}: {sh!r}")
        for p in cmd.params:
            if isinstance(p, click.Option) and not p.hidden and not p.help:
                missing.append(f"{' '.join(path)} {p.opts[0]}")
    assert not missing, "options without help:\n" + "\n".join(missing)
    assert not short, "commands whose short help is cut or missing:\n" + "\n".join(short)


def test_evaluate_commands_share_option_names():
    ev = main.get_command(click.Context(main), "evaluate")
    ctx = click.Context(ev)
    names = {n: {o for p in ev.get_command(ctx, n).params if isinstance(p, click.Option) and not p.hidden
                 for o in p.opts + p.secondary_opts} for n in ev.list_commands(ctx)}
    shared = {"--data", "--split", "--out", "--limit", "--score-threshold", "--plots", "--no-plots", "--progress",
              "--no-progress", "--overwrite"}
    for n in ("approach", "pose", "position", "segmentation", "detection"):
        assert shared <= names[n], (n, shared - names[n])


def _options(cmd: click.Command) -> set[str]:
    return {o for p in cmd.params if isinstance(p, click.Option) for o in p.opts + p.secondary_opts}


def test_bench_help_names_only_options_it_has(capsys):
    import re

    import pytest

    from tomatovision.bench import main as bench_main

    with pytest.raises(SystemExit):
        bench_main(["--help"])
    text = capsys.readouterr().out
    named = set(re.findall(r"--[a-z][a-z-]*", text))
    assert named == {"--help", "--out", "--only"}, named  # issue 23: it showed a --frames it does not take


def test_the_threshold_warning_names_an_option_of_every_evaluate_command(tmp_path):
    import re

    import pytest

    from tomatovision.models.weights import operating_threshold

    ck = tmp_path / "ck.pt"
    ck.write_bytes(b"a checkpoint of nobody's manifest")
    with pytest.warns(UserWarning) as rec:
        assert operating_threshold(ck, None, {}, None) == (0.5, "default")
    opts = set(re.findall(r"--[a-z][a-z-]*", str(rec[0].message)))
    assert opts == {"--score-threshold"}, opts  # it said --threshold, which evaluate approach does not take
    ev = main.get_command(click.Context(main), "evaluate")
    ctx = click.Context(ev)
    for n in ("approach", "pose", "position", "segmentation", "detection"):
        assert opts <= _options(ev.get_command(ctx, n)), n


def test_what_models_list_says_trains_a_model_does():
    import re

    from tomatovision.models import available, train_hint
    from tomatovision.paths import REPO

    make = (REPO / "Makefile").read_text()
    recipes = dict(re.findall(r"^([a-z-]+):[^\n]*\n((?:\t[^\n]*\n)*)", make, re.M))
    for name in available():
        hint = train_hint(name)
        targets = re.findall(r"'make ([a-z-]+)'", hint)
        for t in targets:  # the target named publishes this model's weights
            assert f"models publish {name} " in recipes[t], (name, t)
        if not targets:
            assert "make" not in hint.replace("no make target", ""), hint
        assert f"tomatovision train {name} " in hint and f"models publish {name} " in hint
    assert "no make target trains mask-rcnn" in train_hint("mask-rcnn")
    r = CliRunner().invoke(main, ["models", "list"])
    block = r.output.split("mask-rcnn\n", 1)[1].split("\n", 3)[2]
    assert "ready" in block or ("'make weights'" not in block and "tomatovision train mask-rcnn" in block), block


def test_allow_outside_is_read_before_or_after_the_subcommand(tmp_path, monkeypatch):
    import os
    import shutil

    from conftest import write_tiny_dataset

    monkeypatch.delenv("TOMATOVISION_ALLOW_OUTSIDE", raising=False)
    ds = tmp_path / "ds"
    write_tiny_dataset(ds)
    shutil.move(ds / "rgb" / "000001.png", tmp_path / "elsewhere.png")
    (ds / "rgb" / "000001.png").symlink_to(tmp_path / "elsewhere.png")
    assert CliRunner().invoke(main, ["dataset", "info", str(ds)]).exit_code == 1
    for args in (["--allow-outside", "dataset", "info", str(ds)], ["dataset", "info", str(ds), "--allow-outside"],
                 ["dataset", "--allow-outside", "info", str(ds)]):
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 0 and "images: 2" in r.output, (args, r.output)
        assert "TOMATOVISION_ALLOW_OUTSIDE" not in os.environ  # restored after the command
    r = CliRunner().invoke(main, ["dataset", "info", str(ds), "--", "--allow-outside"])  # after '--': an argument
    assert r.exit_code == 2 and "unexpected extra argument" in r.output
