"""``tomatovision evaluate segmentation|detection --data DIR|CARD [--split test] --model NAME --out DIR``."""
from __future__ import annotations

import click

from ..data import DatasetError
from ..engine.options import MATCH_BY
from ..models.base import ModelError
from .options import MATCH_BY_HELP, engine_options


def _run(task: str, data, split, model, weights, out, threshold, max_images, progress, overwrite, options,
         match_by="id", predictions=None, classes=None, plots=True) -> None:
    from pathlib import Path

    from ..data.cards import resolve
    from ..engine.frames import MasksUnavailable, open_run_dataset, require_labels
    from ..evaluation.coco import evaluate_model, summary_lines
    from ..outputs import OutputError, atomic_dir
    from .options import mask_source

    if (model is None) == (predictions is None):
        raise click.UsageError("give either --model NAME or --predictions FILE.json")
    source = mask_source(predictions if predictions is not None else model, "--model", weights=weights,
                         classes=classes, score_threshold=threshold, match_by=match_by)
    try:
        path = resolve(data)
    except DatasetError as e:
        raise click.ClickException(str(e)) from None
    inputs = (path,) if predictions is None else (path, Path(predictions))
    try:
        with atomic_dir(out, overwrite, inputs=inputs) as tmp:  # checked first; renamed into place when whole
            try:
                opened = open_run_dataset(path)  # once: the labels check, the predictions check and the scoring
                require_labels(opened.whole)  # before a model loads or a file is matched
                r = evaluate_model(source, opened, split, tmp, task=task, progress=progress, plots=plots,
                                   max_images=max_images, options=options)
            except (DatasetError, ModelError, MasksUnavailable, ValueError) as e:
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
        click.option("--match-by", default="id", show_default=True, type=click.Choice(MATCH_BY), help=MATCH_BY_HELP),
    ]):
        f = opt(f)
    return engine_options(f)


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
