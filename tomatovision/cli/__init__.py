"""The ``tomatovision`` command line: one sub-module per command group."""
from __future__ import annotations

import click

from .. import __version__


@click.group()
@click.version_option(__version__, prog_name="tomatovision")
@click.option("--allow-outside", is_flag=True,
              help="Read image files outside a dataset's folder (absolute names, '..', links leading out).")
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
    from . import control, dataset, dataset_build, evaluate, evaluate_models, models, run, synth, train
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
    main.add_command(train.train)
    main.add_command(run.regress_cmd)
    main.add_command(review.review)


_register()
