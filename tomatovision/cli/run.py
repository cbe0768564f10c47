"""``tomatovision evaluate all`` and ``tomatovision regress``."""
from __future__ import annotations

import sys

import click

from ..engine.options import ENGINES


@click.command("all")
@click.option("--config", "config", type=click.Path(dir_okay=False), default=None,
              help="Run config (TOML); default eval/configs/all.toml.")
@click.option("--workers", type=click.IntRange(1), default=None, help="Processes (overrides the config).")
@click.option("--engine", type=click.Choice(ENGINES), default=None,
              help="Where the frames and trials run: local processes or Ray tasks (overrides the config).")
@click.option("--address", default=None, help="Ray cluster address with --engine ray (default: a local Ray).")
@click.option("--out", "reports", default="reports", show_default=True, type=click.Path(file_okay=False),
              help="Reports folder; the run goes to OUT/<run-id>/.")
@click.option("--run-id", default=None, help="Name of the run's folder (default: the start time).")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show progress bars.")
def evaluate_all_cmd(config, workers, engine, address, reports, run_id, progress) -> None:
    """Every stage on the default benchmark: models, real photos, estimators (ground-truth and model masks),
    control."""
    from ..pipeline import ConfigError, evaluate_all, load_config

    try:
        cfg = load_config(config)
    except ConfigError as e:
        raise click.UsageError(str(e)) from None
    changes = {k: v for k, v in (("workers", workers), ("engine", engine), ("address", address)) if v}
    if changes:  # validated as the config is (tomatovision.engine.options' rules)
        from pydantic import ValidationError

        from ..config import validation_message

        try:
            cfg = cfg.updated(**changes)
        except ValidationError as e:
            raise click.UsageError(validation_message(e)[1]) from None
    if run_id is not None and (not run_id or run_id in (".", "..") or "/" in run_id or "\\" in run_id):
        raise click.BadParameter(f"{run_id!r} is not a folder name", param_hint="--run-id")
    from ..data import DatasetError

    try:
        path, doc, errors = evaluate_all(cfg, reports, run_id, progress)
    except FileExistsError as e:
        raise click.UsageError(str(e)) from None
    except (DatasetError, ConfigError) as e:
        raise click.ClickException(str(e)) from None
    click.echo((path / "summary.txt").read_text())
    click.echo(f"report: {path / 'index.html'}")
    if errors:
        click.echo(f"FAILED stages: {', '.join(errors)} (see {path}/<stage>/error.txt)", err=True)
        sys.exit(1)


@click.command("regress")
@click.argument("suite", type=click.Path(dir_okay=False))
@click.option("--update-baseline", is_flag=True, help="Write the current values as the new baseline.")
@click.option("--out", default=None, type=click.Path(file_okay=False), help="Keep the stage outputs here.")
def regress_cmd(suite, update_baseline, out) -> None:
    """Run an accuracy-regression suite (a file, or a shipped suite's name: ci, ci-d435, full); exit 1 if any
    metric fell past its allowance."""
    from ..data import DatasetError
    from ..regress import SuiteError, format_checks, run_suite

    try:
        checks, _ = run_suite(suite, update=update_baseline, out_dir=out)
    except SuiteError as e:
        raise click.UsageError(str(e)) from None
    except DatasetError as e:  # the suite's dataset is not built, or is broken
        raise click.ClickException(str(e)) from None
    click.echo(format_checks(checks))
    bad = [c for c in checks if not c.ok]
    if update_baseline:
        click.echo(f"baseline updated: {len(checks)} metrics")
    elif bad:
        click.echo(f"{len(bad)} of {len(checks)} metrics regressed", err=True)
        sys.exit(1)
    else:
        click.echo(f"all {len(checks)} metrics within their allowance")
