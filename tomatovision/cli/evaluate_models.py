"""``tomatovision evaluate segmentation|detection --data DIR|CARD [--split test] --model NAME --out DIR``."""
from __future__ import annotations

import click

from ..data import DatasetError
from ..models.base import ModelError


def _run(task: str, data, split, model, weights, out, threshold, max_images, progress, overwrite,
         predictions=None, classes=None, plots=True) -> None:
    from pathlib import Path

    from ..data.cards import resolve
    from ..metrics.model_eval import evaluate_model, summary_lines
    from .evaluate import apply_threads, check_mask_source
    from ..models import get
    from ..outputs import OutputError, atomic_dir

    if (model is None) == (predictions is None):
        raise click.UsageError("give either --model NAME or --predictions FILE.json")
    if classes is not None and model is not None and model not in ("yolo-seg", "mask-rcnn"):
        raise click.UsageError(f"--classes maps a predictions file's or a yolo-seg / mask-rcnn checkpoint's "
                               f"classes; {model} has one class")
    if weights is not None and predictions is not None:
        raise click.UsageError("--weights is for --model; a predictions file has no weights")
    check_mask_source(model, "--model", predictions is not None)
    meta = click.get_current_context().meta
    try:
        source = resolve(data)
    except DatasetError as e:
        raise click.ClickException(str(e)) from None
    inputs = (source,) if predictions is None else (source, Path(predictions))
    try:
        with atomic_dir(out, overwrite, inputs=inputs) as tmp:  # checked first; renamed into place when whole
            try:
                from ..data import load
                from ..engine.frames import predictions_model, require_labels

                whole = load(source, check_images=False)
                require_labels(whole)  # before a model loads or a file is matched: an unlabelled dataset's error
                if predictions is not None:
                    m = predictions_model(predictions, whole.split(split), classes,
                                          threshold, whole.images, meta.get("match_by", "id"))
                else:
                    m = get(model, weights=weights, **({"classes": classes} if classes else {}))
                if meta.get("address") and meta.get("engine") != "ray":
                    raise click.UsageError("--address is a Ray cluster's: give --engine ray with it")
                apply_threads(meta.get("threads"))
                r = evaluate_model(m, data, split, tmp, task=task, threshold=threshold, progress=progress, plots=plots,
                                   max_images=max_images, workers=meta.get("workers", 1),
                                   engine=meta.get("engine", "local"), address=meta.get("address"))
            except (DatasetError, ModelError, ValueError) as e:
                raise click.ClickException(str(e)) from None
    except OutputError as e:
        raise click.UsageError(str(e)) from None
    click.echo("\n".join(summary_lines(r)))
    click.echo(f"wrote {', '.join(['metrics.json', *r.get('files', {}).values()])} to {out}")


def _options(f):
    """The options of both commands; names as on the estimator evaluations (the old ones stay, hidden)."""
    for opt in reversed([
        click.option("--data", required=True, metavar="DIR|CARD", help="Dataset folder or built card name."),
        click.option("--split", default="test", show_default=True, help="Split to score ('all' for every image)."),
        click.option("--model", "model", default=None, help="Registered model name (tomatovision models list)."),
        click.option("--predictions", default=None, type=click.Path(dir_okay=False), metavar="FILE.json",
                     help="Score a COCO results file instead of a model (detectron2, mmdetection, ultralytics "
                          "save_json; image ids = the dataset's)."),
        click.option("--classes", default=None, metavar="THEIRS=OURS,...",
                     help="Map a predictions file's category ids or names (e.g. 0=fruit,1=peduncle), or a "
                          "yolo-seg / mask-rcnn checkpoint's class names or label ids (tomato=fruit,stem=main_stem) "
                          "to ours; '-' drops one. Default: the dataset's ids / the checkpoint's own names."),
        click.option("--weights", default=None, help="Checkpoint path or manifest name (default: the shipped one)."),
        click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder."),
        click.option("--score-threshold", "threshold", default=None, type=click.FloatRange(0, 1),
                     help="Operating score threshold (default: the model's; 0.5 for a predictions file)."),
        click.option("--threshold", "threshold_alias", default=None, type=click.FloatRange(0, 1), hidden=True),
        click.option("--limit", "max_images", default=None, type=click.IntRange(1),
                     help="Only the first N images (quick looks)."),
        click.option("--max-images", "max_images_alias", default=None, type=click.IntRange(1), hidden=True),
        click.option("--plots/--no-plots", default=True, show_default=True,
                     help="Write the PNG figures (PR, confidence curves, confusion matrix)."),
        click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar."),
        click.option("--overwrite", is_flag=True, help="Replace a non-empty --out folder (whole)."),
    ]):
        f = opt(f)
    from .evaluate import engine_options, match_by_option

    return match_by_option(engine_options(f))


def _merge_aliases(kw: dict) -> dict:
    """Old option names (hidden aliases for a release): --threshold, --max-images."""
    for new, old in (("threshold", "threshold_alias"), ("max_images", "max_images_alias")):
        v = kw.pop(old)
        if v is not None:
            if kw[new] is not None and kw[new] != v:
                raise click.UsageError(f"--{old.replace('_alias', '').replace('_', '-')} is the old name of "
                                       f"--{'score-threshold' if new == 'threshold' else 'limit'}; give one")
            kw[new] = v
    return kw


@click.command("segmentation")
@_options
def segmentation(**kw) -> None:
    """Score a model's (or a predictions file's) instance masks and boxes; the operating point uses mask IoU."""
    _run("segmentation", **_merge_aliases(kw))


@click.command("detection")
@_options
def detection(**kw) -> None:
    """Score a model's (or a predictions file's) boxes and masks; the operating point uses box IoU."""
    _run("detection", **_merge_aliases(kw))
