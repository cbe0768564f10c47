"""``tomatovision predict DATA --model M --out DIR``: a model and the estimators on any dataset, labelled or not
(docs/predict.md)."""
from __future__ import annotations

import click

from .options import engine_options, mask_source


@click.command("predict", short_help="Run a model and the estimators on a dataset (labelled or not).")
@click.argument("data", metavar="DIR|CARD")
@click.option("--model", "model", required=True, metavar="NAME",
              help="A model of the zoo (tomatovision models list).")
@click.option("--weights", default=None, metavar="PATH|NAME",
              help="A checkpoint path or manifest name (default: the shipped one).")
@click.option("--classes", default=None, metavar="CKPT_CLASS=CLASS,...",
              help="Map a yolo-seg / mask-rcnn checkpoint's classes to ours.")
@click.option("--split", default="all", show_default=True, help="Split to run on ('all' for every frame).")
@click.option("--score-threshold", "threshold", default=None, type=click.FloatRange(0, 1),
              help="Fruits at or above this score go in the table and overlays (default: the model's own); "
                   "predictions.json keeps every prediction.")
@click.option("--limit", default=None, type=click.IntRange(1), help="Only the first N frames.")
@click.option("--overlays/--no-overlays", default=True, show_default=True, help="Write overlays/*.jpg.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Output folder (new).")
@click.option("--overwrite", is_flag=True, help="Replace a non-empty --out folder (whole).")
@engine_options
def predict(data, model, weights, classes, split, threshold, limit, overlays, progress, out, overwrite,
            options) -> None:
    """Run MODEL on every frame of DATA and estimate each predicted fruit's 3-D centre, pose and approach.

    Writes fruits.csv and fruits.json (per fruit: frame, instance, score, box, mask RLE and, where the frame has
    depth, centre, radius, phi, theta and approach, with the reason for each refusal), predictions.json (a COCO
    results file of every prediction: `tomatovision review DATA --predictions OUT/predictions.json` turns them
    into labels), overlays/*.jpg and summary.json. RGB-only data gets fruits without 3-D estimates, and says so.
    """
    from ..data import DatasetError
    from ..data.cards import resolve
    from ..engine.frames import MasksUnavailable, run
    from ..outputs import OutputError, atomic_dir
    from ..predict import Predictor, write_outputs

    if model.lower().endswith(".json"):
        raise click.BadParameter("predict runs a model; a predictions file is already predictions (review it with "
                                 "`tomatovision review DATA --predictions FILE.json`)", param_hint="--model")
    src = mask_source(model, "--model", weights=weights, classes=classes, score_threshold=threshold)
    try:
        source = resolve(data)
    except DatasetError as e:
        raise click.ClickException(str(e)) from None
    try:
        with atomic_dir(out, overwrite, inputs=(source,)) as tmp:
            try:
                (res,) = run([Predictor(overlays)], source, split=None if split == "all" else split, masks=src,
                             limit=limit, progress=progress, options=options)
            except MasksUnavailable as e:  # a model that cannot load (weights, optional packages)
                raise click.ClickException(str(e).replace("--masks", "--model")) from None
            except (DatasetError, ValueError) as e:
                raise click.ClickException(str(e)) from None
            res.metrics["dataset"] = str(data)
            paths = write_outputs(res, tmp)
    except OutputError as e:
        raise click.UsageError(str(e)) from None
    click.echo(str(res))
    t = res.timing
    if t.get("frames"):
        click.echo(f"time per frame: decoding {t['decode_ms_per_frame']:.1f} ms, model "
                   f"{1000 * t.get('predict_s', 0) / t['frames']:.1f} ms, estimators {t['estimators_ms_per_frame']:.1f} ms")
    click.echo(f"wrote {', '.join(p.name for p in paths.values())} to {out}")
    click.echo(f"next: tomatovision review {data} --predictions {out}/predictions.json   (accept fruits as labels)")
