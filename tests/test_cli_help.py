"""Every command and option of the CLI says what it does (issue: options without help, cut short help)."""
from __future__ import annotations

import click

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
