"""The ``tomatovision`` command line: one sub-module per command group."""
from __future__ import annotations

import click

from .. import __version__


def _interrupted(e: BaseException) -> bool:
    """A Ctrl+C, or an error raised while one was being handled (open3d's import turns a Ctrl+C into an
    ImportError)."""
    while e is not None:
        if isinstance(e, KeyboardInterrupt):
            return True
        e = e.__context__ or e.__cause__
    return False


class _Main(click.Group):
    """The root group: Ctrl+C at any moment is "Aborted" with exit code 130 (outputs are built beside their
    target and renamed, so nothing half-written stays); a Ray cluster that cannot be joined is a one-line
    error (exit 1). Root options that apply to every command (``--allow-outside``) may be given anywhere
    before a ``--``: after the subcommand too."""

    ANYWHERE = ("--allow-outside",)

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if ctx.parent is None:
            end = args.index("--") if "--" in args else len(args)
            moved = [a for a in args[:end] if a in self.ANYWHERE]
            if moved:  # moved to the front, where the root group reads it
                args = [*dict.fromkeys(moved), *(a for a in args[:end] if a not in self.ANYWHERE), *args[end:]]
        return super().parse_args(ctx, args)

    def invoke(self, ctx: click.Context):
        from ..engine.ray_engine import RayUnavailable

        try:
            return super().invoke(ctx)
        except RayUnavailable as e:
            raise click.ClickException(str(e)) from None
        except (KeyboardInterrupt, ImportError) as e:
            if not _interrupted(e):
                raise
            click.echo("Aborted (Ctrl+C); nothing half-written was kept", err=True)
            raise click.exceptions.Exit(130) from None


@click.group(cls=_Main)
@click.version_option(__version__, prog_name="tomatovision")
@click.option("--allow-outside", is_flag=True,
              help="Read image files outside a dataset's folder (absolute names, '..', links leading out); "
                   "may also be given after the subcommand.")
@click.pass_context
def main(ctx: click.Context, allow_outside: bool) -> None:
    """Offline perception evaluation for tomato-harvesting robots."""
    import os

    from threadpoolctl import threadpool_limits

    if allow_outside:  # read by tomatovision.data.load (worker processes inherit it); restored afterwards
        old = os.environ.get("TOMATOVISION_ALLOW_OUTSIDE")
        os.environ["TOMATOVISION_ALLOW_OUTSIDE"] = "1"
        ctx.call_on_close(lambda: os.environ.pop("TOMATOVISION_ALLOW_OUTSIDE") if old is None
                          else os.environ.__setitem__("TOMATOVISION_ALLOW_OUTSIDE", old))

    threadpool_limits(1, user_api="blas")  # many small solves: BLAS threads only add contention


def _register() -> None:
    from . import control, dataset, dataset_build, evaluate, evaluate_models, models, predict, run, synth, train
    from . import review

    main.add_command(synth.synth)
    dataset.dataset.add_command(dataset_build.build)
    dataset.dataset.add_command(dataset_build.verify_cmd)
    dataset.dataset.add_command(dataset_build.fingerprint_cmd)
    dataset.dataset.add_command(dataset_build.path)
    main.add_command(dataset.dataset)
    for cmd in (evaluate_models.segmentation, evaluate_models.detection, control.control, run.evaluate_all_cmd):
        evaluate.evaluate.add_command(cmd)
    main.add_command(evaluate.evaluate)
    main.add_command(models.models)
    main.add_command(predict.predict)
    main.add_command(train.train)
    main.add_command(run.regress_cmd)
    main.add_command(review.review)


_register()
