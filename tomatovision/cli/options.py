"""The options several commands share, each group resolved once into its run value and passed to the command
as one argument: ``options`` (:class:`~tomatovision.engine.options.EngineOptions`) and ``source``
(:class:`~tomatovision.engine.options.MaskSource`). A combination that cannot work is a usage error (exit 2)
naming the options, from the one set of rules in :mod:`tomatovision.engine.options`."""
from __future__ import annotations

import functools

import click

from ..engine.options import ENGINES, MATCH_BY, EngineOptions, MaskSource, OptionsError


def _apply(f, opts):
    for o in reversed(opts):
        f = o(f)
    return f


def engine_options(f):
    """--workers / --engine / --address / --threads -> ``options=EngineOptions(...)``."""
    @functools.wraps(f)
    def wrapper(*args, workers, engine, address, threads, **kw):
        try:
            options = EngineOptions(engine, workers, address, threads)
        except OptionsError as e:
            raise click.UsageError(str(e)) from None
        return f(*args, options=options, **kw)

    return _apply(wrapper, [
        click.option("--workers", default=1, show_default=True, type=click.IntRange(1),
                     help="Processes (or Ray CPUs); results equal a serial run."),
        click.option("--engine", default="local", show_default=True, type=click.Choice(ENGINES),
                     help="Run the items in local processes or as Ray tasks (docs/scale.md)."),
        click.option("--address", default=None, help="Ray cluster address for --engine ray (default: start a local Ray)."),
        click.option("--threads", default=None, type=click.IntRange(1),
                     help="torch threads of a model's inference (reported beside its latency; default: torch's own)."),
    ])


def parse_classes_option(value: str | None) -> dict | None:
    """--classes parsed (BadParameter naming the option otherwise)."""
    from ..models.predictions import parse_classes

    try:
        return parse_classes(value)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--classes") from None


def mask_source(masks, option: str, *, weights=None, classes=None, score_threshold=None,
                match_by: str = "id") -> MaskSource:
    """A MaskSource from command-line values: an unknown model (naming ``option`` and the known models) and every
    combination :class:`MaskSource` refuses are usage errors."""
    from ..engine.frames import unknown_model

    try:
        source = MaskSource(masks, weights, parse_classes_option(classes) if isinstance(classes, str) else classes,
                            score_threshold, match_by)
    except OptionsError as e:
        raise click.UsageError(str(e)) from None
    if source.kind == "model":
        err = unknown_model(source.masks, option)
        if err is not None:
            raise click.UsageError(str(err))
    return source


MATCH_BY_HELP = ("How a predictions file names images: the dataset's image ids, or file names (file_name, or "
                 "image_id as a file name) for tools that keep no ids.")


def mask_source_options(f):
    """--masks / --classes / --weights / --score-threshold / --match-by -> ``source=MaskSource(...)``."""
    @functools.wraps(f)
    def wrapper(*args, masks, classes, weights, score_threshold, match_by, **kw):
        return f(*args, source=mask_source(masks, "--masks", weights=weights, classes=classes,
                                           score_threshold=score_threshold, match_by=match_by), **kw)

    return _apply(wrapper, [
        click.option("--masks", default="gt", show_default=True, metavar="gt|MODEL|FILE.json",
                     help="Score with the ground-truth masks, a model's predictions or a COCO results file's "
                          "(detectron2, mmdetection, ultralytics save_json), matched by mask IoU >= 0.5."),
        click.option("--classes", default=None, metavar="FILE_CAT=CLASS,...",
                     help="For --masks FILE.json: map the file's category ids or names to ours "
                          "(e.g. 0=fruit,1=peduncle or tomato=fruit,stem=main_stem; '-' drops one). "
                          "Default: the dataset's own category ids."),
        click.option("--weights", default=None, metavar="PATH|NAME",
                     help="For --masks MODEL: a checkpoint path or manifest name (default: the shipped one); "
                          "--classes then maps a yolo-seg / mask-rcnn checkpoint's classes."),
        click.option("--score-threshold", default=None, type=click.FloatRange(0, 1),
                     help="Prediction score threshold for --masks MODEL / FILE.json (default: the model's own; "
                          "0.5 for a predictions file)."),
        click.option("--match-by", default="id", show_default=True, type=click.Choice(MATCH_BY), help=MATCH_BY_HELP),
    ])
