"""``tomatovision evaluate approach|pose|position``: score the estimators against the labels (docs/evaluation.md)."""
from __future__ import annotations

import click


@click.group()
def evaluate() -> None:
    """Score estimators and models against the labels."""


def _store_classes(ctx, param, value):
    """--classes, parsed once and kept on the context for _run (tomatovision.models.predictions)."""
    if value is not None:
        from ..models.predictions import parse_classes

        try:
            ctx.meta["classes"] = parse_classes(value)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="--classes") from None
    return value


def _store_weights(ctx, param, value):
    if value is not None:
        ctx.meta["weights"] = value
    return value


def _store(name):
    def cb(ctx, param, value):
        ctx.meta[name] = value
        return value
    return cb


def match_by_option(f):
    """--match-by id|file_name for a predictions file (kept on the click context: ``ctx.meta["match_by"]``)."""
    from ..models.predictions import MATCH_BY

    return click.option("--match-by", default="id", show_default=True, type=click.Choice(MATCH_BY),
                        expose_value=False, callback=_store("match_by"),
                        help="How a predictions file names images: the dataset's image ids, or file names "
                             "(file_name, or image_id as a file name) for tools that keep no ids.")(f)


def check_mask_source(masks: str | None, option: str, predictions: bool) -> None:
    """Usage errors of a model name or predictions file option: an unknown model (naming ``option`` and the
    known models) and --match-by without a predictions file."""
    from ..engine.frames import unknown_model

    meta = click.get_current_context().meta
    if meta.get("match_by", "id") != "id" and not predictions:
        raise click.UsageError("--match-by matches a predictions file's records to images: give it with a "
                               "predictions file (FILE.json)")
    err = None if masks is None or predictions or masks == "gt" else unknown_model(masks, option)
    if err is not None:
        raise click.UsageError(str(err))


def print_predictions_note(info: dict | None) -> None:
    """What of a predictions file was not scored (unknown ids / names / categories), said once."""
    from ..models.predictions import summary_line

    note = summary_line(info or {})
    if note:
        click.echo(note)


def engine_options(f):
    """--workers / --engine / --address / --threads, kept on the click context (``ctx.meta``)."""
    opts = [
        click.option("--workers", default=1, show_default=True, type=click.IntRange(1), expose_value=False,
                     callback=_store("workers"), help="Processes (or Ray CPUs); results equal a serial run."),
        click.option("--engine", default="local", show_default=True, type=click.Choice(["local", "ray"]),
                     expose_value=False, callback=_store("engine"),
                     help="Run the frames in local processes or as Ray tasks (docs/scale.md)."),
        click.option("--address", default=None, expose_value=False, callback=_store("address"),
                     help="Ray cluster address for --engine ray (default: start a local Ray)."),
        click.option("--threads", default=None, type=click.IntRange(1), expose_value=False,
                     callback=_store("threads"), help="torch threads of a model's inference (reported beside "
                                                      "its latency; default: torch's own)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def apply_threads(threads) -> None:
    """torch.set_num_threads for --threads (a model's inference; recorded in latency_ms.threads)."""
    if threads:
        import torch

        torch.set_num_threads(int(threads))


def _common(f):
    """Options every evaluate command shares."""
    opts = [
        click.option("--data", "data", required=True, metavar="DIR|CARD", help="Dataset folder or built card name."),
        click.option("--split", default="test", show_default=True, help="Split to score ('all' for every image)."),
        click.option("--masks", default="gt", show_default=True, metavar="gt|MODEL|FILE.json",
                     help="Score with the ground-truth masks, a model's predictions or a COCO results file's "
                          "(detectron2, mmdetection, ultralytics save_json), matched by mask IoU >= 0.5."),
        click.option("--classes", default=None, expose_value=False, callback=_store_classes,
                     metavar="FILE_CAT=CLASS,...",
                     help="For --masks FILE.json: map the file's category ids or names to ours "
                          "(e.g. 0=fruit,1=peduncle or tomato=fruit,stem=main_stem; '-' drops one). "
                          "Default: the dataset's own category ids."),
        click.option("--weights", default=None, expose_value=False, callback=_store_weights, metavar="PATH|NAME",
                     help="For --masks MODEL: a checkpoint path or manifest name (default: the shipped one); "
                          "--classes then maps a yolo-seg / mask-rcnn checkpoint's classes."),
        click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Output folder."),
        click.option("--seed", default=0, show_default=True, help="Seed of the bootstrap and the estimators."),
        click.option("--resamples", default=2000, show_default=True, type=click.IntRange(100),
                     help="Bootstrap resamples (>= 100)."),
        click.option("--limit", default=None, type=click.IntRange(1), help="Only the first N frames (quick looks)."),
        click.option("--score-threshold", default=None, type=float,
                     help="Prediction score threshold for --masks MODEL (default: the model's own)."),
        click.option("--plots/--no-plots", default=True, show_default=True, help="Write the PNG figures."),
        click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar."),
        click.option("--overwrite", is_flag=True, help="Replace a non-empty --out folder (whole)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return match_by_option(engine_options(f))


def _split_list(value: str, known: tuple[str, ...], name: str) -> tuple[str, ...]:
    items = tuple(v.strip() for v in value.split(",") if v.strip())
    bad = [v for v in items if v not in known]
    if bad or not items:
        raise click.BadParameter(f"{', '.join(bad) or value!r} not among {', '.join(known)}", param_hint=name)
    return items


def _run(evaluator, data, split, masks, out, limit, score_threshold, plots, progress, overwrite=False) -> None:
    from ..data import DatasetError
    from ..data.cards import resolve
    from ..evaluation import MasksUnavailable, run
    from ..outputs import OutputError, atomic_dir

    from pathlib import Path

    from ..evaluation.runner import is_predictions_file

    meta = click.get_current_context().meta
    classes, weights = meta.get("classes"), meta.get("weights")
    engine, address = meta.get("engine", "local"), meta.get("address")
    if address and engine != "ray":
        raise click.UsageError("--address is a Ray cluster's: give --engine ray with it")
    apply_threads(meta.get("threads"))
    check_mask_source(masks, "--masks", is_predictions_file(masks))
    if weights is not None and (masks == "gt" or is_predictions_file(masks)):
        raise click.UsageError("--weights is for --masks MODEL (a model's checkpoint)")
    if classes is not None and not is_predictions_file(masks) and (weights is None or masks not in (
            "yolo-seg", "mask-rcnn")):
        raise click.UsageError("--classes maps a predictions file's categories (--masks FILE.json) or a yolo-seg / "
                               "mask-rcnn checkpoint's classes (--masks MODEL --weights PATH)")
    try:
        source = resolve(data)
    except DatasetError as e:
        raise click.ClickException(str(e)) from None
    inputs = (source, Path(masks)) if is_predictions_file(masks) else (source,)
    try:
        with atomic_dir(out, overwrite, inputs=inputs) as tmp:  # checked first; renamed into place when whole
            try:
                (res,) = run([evaluator], data, split=None if split == "all" else split, masks=masks, limit=limit,
                             progress=progress, score_threshold=score_threshold, classes=classes,
                             weights=weights, workers=meta.get("workers", 1), engine=engine, address=address,
                             match_by=meta.get("match_by", "id"))
            except MasksUnavailable as e:
                raise click.UsageError(str(e)) from None
            except DatasetError as e:
                raise click.ClickException(str(e)) from None
            paths = res.save(tmp, plots=plots)
    except OutputError as e:
        raise click.UsageError(str(e)) from None
    click.echo(str(res))
    print_predictions_note(res.metrics.get("model"))
    t = res.timing
    if t.get("frames"):
        click.echo(f"\ntime per frame: PNG decoding {t['decode_ms_per_frame']:.1f} ms, {res.task} estimators "
                   f"{t['estimators_ms_per_frame']:.1f} ms ({t['estimator_vs_decode']}x decoding)")
    click.echo(f"\nwrote {', '.join(p.name for p in paths.values())} to {out}")


@evaluate.command("approach")
@_common
@click.option("--methods", default=None,
              help="Comma-separated approach methods: ellipse (paper), sweep-3d (ours), ellipse-depth (ours; "
                   "equals ellipse on ground-truth masks) [default: ellipse,sweep-3d].")
def approach_cmd(data, split, masks, out, seed, resamples, limit, score_threshold, plots, progress, overwrite,
                 methods) -> None:
    """Approach-direction accuracy by peduncle category I / II / III, their mean and the confusion matrix."""
    from ..evaluation.approach import DEFAULT_METHODS, ApproachEvaluator, available_methods

    known = available_methods()
    chosen = DEFAULT_METHODS if methods is None else _split_list(methods, known, "--methods")
    ev = ApproachEvaluator(chosen, seed=seed, n_resamples=resamples)
    _run(ev, data, split, masks, out, limit, score_threshold, plots, progress, overwrite)


@evaluate.command("pose")
@_common
@click.option("--theta-modes", default="metric,eq7,eq2-pixels,conjugate,spheroid", show_default=True,
              help="Comma-separated theta modes (metric, eq7, eq2-pixels: eqs. 2 / 7; spheroid: ours).")
def pose_cmd(data, split, masks, out, seed, resamples, limit, score_threshold, plots, progress, overwrite,
             theta_modes) -> None:
    """phi and theta errors (MAE, median, P90) of the elongated, well-visible fruits, per theta mode."""
    from ..evaluation.pose import MODES, PoseEvaluator

    ev = PoseEvaluator(_split_list(theta_modes, MODES, "--theta-modes"), seed=seed, n_resamples=resamples)
    _run(ev, data, split, masks, out, limit, score_threshold, plots, progress, overwrite)


@evaluate.command("position")
@_common
@click.option("--methods", default="bbox-mean,cap-mean,sphere-lsq,sphere-ransac", show_default=True,
              help="Comma-separated position methods (bbox-mean = paper).")
@click.option("--regions", default="mask,box", show_default=True, help="Comma-separated regions (mask, box).")
def position_cmd(data, split, masks, out, seed, resamples, limit, score_threshold, plots, progress, overwrite,
                 methods, regions) -> None:
    """Fruit-centre error (median, mean, RMSE, bias) per method x region and 10 cm bin, beside the noise floor."""
    from ..estimators.position import REGIONS
    from ..evaluation.position import METHODS, PositionEvaluator

    ev = PositionEvaluator(_split_list(methods, METHODS, "--methods"), _split_list(regions, REGIONS, "--regions"),
                           seed=seed, n_resamples=resamples)
    _run(ev, data, split, masks, out, limit, score_threshold, plots, progress, overwrite)


@evaluate.command("approach-sensitivity")
@click.option("--data", "data", required=True, metavar="DIR|CARD", help="A generated dataset (folder or card).")
@click.option("--split", default="val", show_default=True, help="Split to score ('all' for every image).")
@click.option("--radii", default="20,30,40,50", show_default=True,
              help="End-effector radii (mm) to relabel with, comma-separated.")
@click.option("--methods", default="ellipse,sweep-3d", show_default=True, help="Comma-separated approach methods.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--resamples", default=1000, show_default=True, type=click.IntRange(100), help="Bootstrap resamples.")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(1), help="Processes.")
@click.option("--limit", default=None, type=click.IntRange(1), help="Only the first N frames (quick looks).")
@click.option("--overwrite", is_flag=True, help="Replace a non-empty --out folder (whole).")
def approach_sensitivity_cmd(data, split, radii, methods, out, resamples, workers, limit, overwrite) -> None:
    """Label mix and approach accuracy when the label's end-effector radius changes (relabelled exactly)."""
    import json

    from ..data import DatasetError
    from ..data.cards import resolve
    from ..evaluation.approach import available_methods
    from ..evaluation.sensitivity import format_sensitivity, label_protocol_sensitivity
    from ..outputs import OutputError, atomic_dir

    try:
        rs = tuple(float(r) / 1000 for r in radii.split(",") if r.strip())
    except ValueError:
        raise click.BadParameter(f"{radii!r} is not a list of millimetres", param_hint="--radii") from None
    chosen = _split_list(methods, available_methods(), "--methods")
    try:
        source = resolve(data)
        with atomic_dir(out, overwrite, inputs=(source,)) as tmp:
            rows = label_protocol_sensitivity(data, split=None if split == "all" else split, radii=rs,
                                              methods=chosen, n_resamples=resamples, workers=workers, limit=limit)
            table = format_sensitivity(rows)
            (tmp / "sensitivity.json").write_text(json.dumps({"dataset": str(data), "split": split, "rows": rows},
                                                             indent=1))
            (tmp / "sensitivity.md").write_text(table + "\n")
    except (DatasetError, ValueError) as e:
        raise click.ClickException(str(e)) from None
    except OutputError as e:
        raise click.UsageError(str(e)) from None
    click.echo(table)
    click.echo(f"\nwrote sensitivity.json, sensitivity.md to {out}")
