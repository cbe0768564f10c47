"""``tomatovision evaluate approach|pose|position``: score the estimators against the labels (docs/evaluation.md)."""
from __future__ import annotations

import click

from .options import engine_options, mask_source_options


@click.group()
def evaluate() -> None:
    """Score estimators and models against the labels."""


def print_predictions_note(info: dict | None) -> None:
    """What of a predictions file was not scored (unknown ids / names / categories), said once."""
    from ..models.predictions import summary_line

    note = summary_line(info or {})
    if note:
        click.echo(note)


def _common(f):
    """Options every evaluate command shares (the mask source and the engine resolved once: cli/options.py)."""
    opts = [
        click.option("--data", "data", required=True, metavar="DIR|CARD", help="Dataset folder or built card name."),
        click.option("--split", default="test", show_default=True, help="Split to score ('all' for every image)."),
        click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Output folder."),
        click.option("--seed", default=0, show_default=True, help="Seed of the bootstrap and the estimators."),
        click.option("--resamples", default=2000, show_default=True, type=click.IntRange(100),
                     help="Bootstrap resamples (>= 100)."),
        click.option("--limit", default=None, type=click.IntRange(1), help="Only the first N frames (quick looks)."),
        click.option("--plots/--no-plots", default=True, show_default=True, help="Write the PNG figures."),
        click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar."),
        click.option("--overwrite", is_flag=True, help="Replace a non-empty --out folder (whole)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return mask_source_options(engine_options(f))


def _split_list(value: str, known: tuple[str, ...], name: str) -> tuple[str, ...]:
    items = tuple(v.strip() for v in value.split(",") if v.strip())
    bad = [v for v in items if v not in known]
    if bad or not items:
        raise click.BadParameter(f"{', '.join(bad) or value!r} not among {', '.join(known)}", param_hint=name)
    return items


def _run(evaluator, data, split, source, out, limit, plots, progress, overwrite, options) -> None:
    from pathlib import Path

    from ..data import DatasetError
    from ..data.cards import resolve
    from ..engine.frames import MasksUnavailable, run
    from ..outputs import OutputError, atomic_dir

    try:
        path = resolve(data)
    except DatasetError as e:
        raise click.ClickException(str(e)) from None
    inputs = (path, Path(source.masks)) if source.kind == "file" else (path,)
    try:
        with atomic_dir(out, overwrite, inputs=inputs) as tmp:  # checked first; renamed into place when whole
            try:
                (res,) = run([evaluator], path, split=None if split == "all" else split, masks=source, limit=limit,
                             progress=progress, options=options)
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
def approach_cmd(data, split, source, out, seed, resamples, limit, plots, progress, overwrite, options,
                 methods) -> None:
    """Approach-direction accuracy by peduncle category I / II / III, their mean and the confusion matrix."""
    from ..evaluation.approach import DEFAULT_METHODS, ApproachEvaluator, available_methods

    known = available_methods()
    chosen = DEFAULT_METHODS if methods is None else _split_list(methods, known, "--methods")
    ev = ApproachEvaluator(chosen, seed=seed, n_resamples=resamples)
    _run(ev, data, split, source, out, limit, plots, progress, overwrite, options)


@evaluate.command("pose")
@_common
@click.option("--theta-modes", default="metric,eq7,eq2-pixels,conjugate,spheroid", show_default=True,
              help="Comma-separated theta modes (metric, eq7, eq2-pixels: eqs. 2 / 7; spheroid: ours).")
def pose_cmd(data, split, source, out, seed, resamples, limit, plots, progress, overwrite, options,
             theta_modes) -> None:
    """phi and theta errors (MAE, median, P90) of the elongated, well-visible fruits, per theta mode."""
    from ..evaluation.pose import MODES, PoseEvaluator

    ev = PoseEvaluator(_split_list(theta_modes, MODES, "--theta-modes"), seed=seed, n_resamples=resamples)
    _run(ev, data, split, source, out, limit, plots, progress, overwrite, options)


@evaluate.command("position")
@_common
@click.option("--methods", default="bbox-mean,cap-mean,sphere-lsq,sphere-ransac", show_default=True,
              help="Comma-separated position methods (bbox-mean = paper).")
@click.option("--regions", default="mask,box", show_default=True, help="Comma-separated regions (mask, box).")
def position_cmd(data, split, source, out, seed, resamples, limit, plots, progress, overwrite, options,
                 methods, regions) -> None:
    """Fruit-centre error (median, mean, RMSE, bias) per method x region and 10 cm bin, beside the noise floor."""
    from ..estimators.position import REGIONS
    from ..evaluation.position import METHODS, PositionEvaluator

    ev = PositionEvaluator(_split_list(methods, METHODS, "--methods"), _split_list(regions, REGIONS, "--regions"),
                           seed=seed, n_resamples=resamples)
    _run(ev, data, split, source, out, limit, plots, progress, overwrite, options)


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
