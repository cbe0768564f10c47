"""``tomatovision models list``: each registered model with its classes, weights and status."""
from __future__ import annotations

import json

import click


@click.group()
def models() -> None:
    """The model zoo."""


@models.command("list")
@click.option("--json", "as_json", is_flag=True, help="print JSON instead of a table")
def list_models(as_json: bool) -> None:
    """List the registered models: classes, shipped weights, status."""
    from ..models import available, info

    rows = [info(n) for n in available()]
    if as_json:
        click.echo(json.dumps(rows, indent=1))
        return
    for r in rows:
        click.echo(f"{r['name']}")
        click.echo(f"  classes: {', '.join(r['classes'])}")
        click.echo(f"  weights: {r['weights'] or '-'}")
        click.echo(f"  status:  {r['status']}")


@models.command("publish")
@click.argument("model")
@click.argument("checkpoint", type=click.Path(exists=True, dir_okay=False))
@click.option("--name", required=True, help="manifest name; the file becomes weights/<name>.pt")
@click.option("--data", default="tomato-synth-v1", show_default=True, help="dataset with val and test splits")
@click.option("--task", default="detection", show_default=True, type=click.Choice(["detection", "segmentation"]),
              help="Which IoU the operating point and the published metrics use (box or mask).")
@click.option("--target-precision", default=0.96, show_default=True, type=click.FloatRange(0, 1),
              help="The operating threshold is the lowest score reaching this precision on val.")
@click.option("--train-data", default=None,
              help="dataset it was trained on (default: the checkpoint's record, else --data)")
@click.option("--also", multiple=True, help="another dataset whose test split is scored too (repeatable)")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(1), help="processes scoring the frames")
@click.option("--no-default", is_flag=True, help="do not make it the model's default weights")
def publish(model, checkpoint, name, data, task, target_precision, train_data, also, workers, no_default) -> None:
    """Ship CHECKPOINT as MODEL's weights: threshold on val, metrics on test, manifest entry with sha256."""
    from ..data import DatasetError
    from ..models.base import ModelError
    from ..training.publish import publish as run

    try:
        e = run(model, checkpoint, name, data, task, target_precision=target_precision, default=not no_default,
                train_data=train_data, also=tuple(also), workers=workers)
    except (DatasetError, ModelError) as err:
        raise click.ClickException(str(err)) from None
    t = e["metrics"]["test"]
    click.echo(f"{e['file']}: sha256 {e['sha256'][:12]}..., threshold {e['score_threshold']:.3f}, "
               f"test box AP50 {t['bbox']['AP50']}, mask AP50 {t['segm']['AP50']}, "
               f"precision {t['operating_point']['precision']}, recall {t['operating_point']['recall']}")
    for d, m in e.get("metrics_also", {}).items():
        click.echo(f"  {d} test: box AP50 {m['test']['bbox']['AP50']}, mask AP50 {m['test']['segm']['AP50']}")
