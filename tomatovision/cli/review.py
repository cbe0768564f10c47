"""``tomatovision review DATA``: review a dataset and label its fruits in a local web page (docs/review.md)."""
from __future__ import annotations

import click

from ..models.predictions import MATCH_BY

INSTALL_HINT = ("the review page needs fastapi and uvicorn: pip install 'tomatovision[review]' "
                "(or pip install 'fastapi>=0.110' 'uvicorn>=0.29')")


@click.command("review", short_help="Review a dataset and label fruits in a local web page (127.0.0.1 only).")
@click.argument("data", metavar="DIR|CARD")
@click.option("--predictions", default=None, type=click.Path(dir_okay=False), metavar="FILE.json",
              help="A COCO results file to review against the ground truth (matched / false positive / missed) "
                   "and to label from: accept, correct or reject each predicted fruit.")
@click.option("--model", default=None, metavar="NAME",
              help="A zoo model (tomatovision models list) run on each frame when it is opened, instead of a "
                   "predictions file.")
@click.option("--weights", default=None, metavar="FILE|NAME",
              help="The --model's checkpoint (default: its shipped one).")
@click.option("--match-by", "match_by", default=None, type=click.Choice(MATCH_BY),
              help="How the predictions file names images: our image ids (default) or file names.")
@click.option("--classes", default=None, metavar="FILE_CAT=CLASS,...",
              help="Map the predictions file's category ids or names to ours (e.g. 0=fruit,1=peduncle); "
                   "default: the dataset's category ids. With --model: its class map.")
@click.option("--score-threshold", "threshold", default=None, type=click.FloatRange(0, 1),
              help="Score threshold of the predictions shown and matched (default 0.5).")
@click.option("--port", default=8765, show_default=True, type=click.IntRange(1, 65535),
              help="Port to listen on (on 127.0.0.1).")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Only 127.0.0.1 or localhost: the page writes annotations.json and has no log-in.")
@click.option("--labeller", default=None, help="Name stored with each label (default: your login name).")
def review(data: str, predictions: str | None, model: str | None, weights: str | None, match_by: str | None,
           classes: str | None, threshold: float | None, port: int, host: str, labeller: str | None) -> None:
    """Review a labelled RGB-D dataset in a local web page and label its fruits by hand.

    Review mode lists the frames (filter by split, class, ripeness and, with --predictions, by misses or false
    positives) and shows each frame's masks, boxes and depth with a per-fruit table. Label mode records a
    person's judgement per fruit (approach l/f/r/b, peduncle category 1/2/3, ripeness g/o/e) under
    annotations[].human_label in annotations.json (written atomically, annotations.json.bak made before the
    first write; the 3-D labels are never changed). With --predictions or --model, a predicted fruit can be
    accepted, corrected (brush / polygon) or rejected: an accepted one becomes a fruit annotation whose 3-D
    fields, estimated from the depth, are stored under estimated_3d. The server listens on 127.0.0.1 only.
    """
    try:
        import fastapi  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError:
        raise click.ClickException(INSTALL_HINT) from None
    from ..data import DatasetError
    from ..data.cards import resolve
    from ..review.app import HostRefused, check_host, check_port_free, create_app, serve

    if classes is not None and predictions is None and model is None:
        raise click.UsageError("--classes maps a predictions file's categories: use it with --predictions or --model")
    if predictions is not None and model is not None:
        raise click.UsageError("give --predictions FILE.json or --model NAME, not both")
    if weights is not None and model is None:
        raise click.UsageError("--weights goes with --model NAME")
    if match_by is not None and predictions is None:
        raise click.UsageError("--match-by says how a predictions file names images: use it with --predictions")
    try:
        check_host(host)
    except HostRefused as e:
        raise click.BadParameter(str(e), param_hint="--host") from None
    if model is not None:
        from ..engine.frames import unknown_model

        err = unknown_model(model, "--model")
        if err is not None:
            raise click.UsageError(str(err))
    try:
        app = create_app(resolve(data), predictions, classes, threshold, labeller, model=model, weights=weights,
                         match_by=match_by)
    except (DatasetError, ValueError) as e:
        raise click.ClickException(str(e)) from None
    try:
        check_port_free(port)
    except OSError as e:
        raise click.ClickException(str(e)) from None
    rv = app.state.review
    click.echo(f"{len(rv.order)} frames of {rv.ds.root}"
               + (f", predictions {predictions}" if predictions else "")
               + (f", model {model} (run on each frame when opened)" if model else "")
               + ("" if rv.store.writable else " (read-only: labelling off)"))
    click.echo(f"open http://127.0.0.1:{port}/   (Ctrl+C stops the server)")
    serve(app, port=port, host=host)
