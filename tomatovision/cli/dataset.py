"""``tomatovision dataset build|path|info|show|realism``"""
from __future__ import annotations

import click


@click.group()
def dataset() -> None:
    """Build, locate, summarise and draw datasets."""


# --- info / show / import / export (tomatovision.data.summary, .draw, .importers, .yolo) ------------------

def _open_dataset(arg: str, split: str | None = None):
    """The dataset named by a folder or a built card, optionally one split; user errors as ClickException."""
    from ..data import DatasetError, load
    from ..data.cards import resolve

    try:
        return load(resolve(arg)).split(split)
    except DatasetError as e:
        raise click.ClickException(str(e)) from None


def _run_user_step(fn, *args, **kw):
    """Call fn; bad input (DatasetError), refusals to overwrite and bad arguments become clean CLI errors."""
    from ..data import DatasetError
    from ..outputs import OutputError

    try:
        return fn(*args, **kw)
    except OutputError as e:  # the output folder: bad usage, checked before the work
        raise click.UsageError(str(e)) from None
    except (DatasetError, FileExistsError, ValueError) as e:
        raise click.ClickException(str(e)) from None


def _category_map(pairs: tuple[str, ...]) -> dict | None:
    out = {}
    for p in pairs:
        name, sep, cls = p.partition("=")
        if not sep or not name:
            raise click.BadParameter(f"{p!r} is not NAME=CLASS", param_hint="--map")
        if name in out:
            raise click.BadParameter(f"{name!r} is mapped twice", param_hint="--map")
        out[name] = None if cls.lower() in ("", "none", "drop") else cls
    return out or None


@dataset.command("info")
@click.argument("dataset_arg", metavar="DIR|CARD")
@click.option("--split", default=None, help="Only this split.")
@click.option("--json", "as_json", is_flag=True, help="Print the statistics as JSON.")
def info_cmd(dataset_arg: str, split: str | None, as_json: bool) -> None:
    """Counts by class, split, peduncle category, approach, ripeness; fruit distances; visibility."""
    import json

    from ..data.summary import dataset_info, format_info

    info = dataset_info(_open_dataset(dataset_arg, split))
    click.echo(json.dumps(info, indent=2) if as_json else format_info(info))


@dataset.command("realism")
@click.argument("dataset_arg", metavar="DIR|CARD")
@click.option("--reference", default=None, metavar="DIR|CARD",
              help="Compare with this dataset (e.g. your real photos imported with 'dataset import coco').")
@click.option("--split", default=None, help="Only this split (of both).")
@click.option("--max-images", default=60, show_default=True, type=click.IntRange(1),
              help="Images measured per set, spread evenly.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def realism_cmd(dataset_arg, reference, split, max_images, as_json) -> None:
    """Colour, exposure, texture, noise and JPEG statistics and fruit counts / sizes of a dataset's images,
    against a reference set and against the described real photos (tomatovision.data.realism)."""
    import json

    from ..data.realism import measure

    rep = _run_user_step(measure, _open_dataset(dataset_arg, split), None, max_images, dataset_arg)
    if reference:
        rep.reference = _run_user_step(measure, _open_dataset(reference, split), None, max_images, reference)
    click.echo(json.dumps(rep.to_dict(), indent=2) if as_json else str(rep))


@dataset.command("show")
@click.argument("dataset_arg", metavar="DIR|CARD")
@click.option("--frame", "index", type=int, required=True, help="Image index (0-based) in the dataset or split.")
@click.option("--out", "out", type=click.Path(dir_okay=False), required=True, help="PNG to write.")
@click.option("--split", default=None, help="Index into this split.")
def show_cmd(dataset_arg: str, index: int, out: str, split: str | None) -> None:
    """Draw one frame: masks, boxes, fruit centres, approach marks, and its depth."""
    from pathlib import Path

    import cv2

    from ..data.draw import show_frame

    if Path(out).suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise click.BadParameter(f"{out!r} needs a .png or .jpg name", param_hint="--out")
    ds = _open_dataset(dataset_arg, split)
    if not 0 <= index < len(ds):
        raise click.BadParameter(f"{index} is not in 0..{len(ds) - 1}", param_hint="--frame")
    if Path(out).exists():
        raise click.BadParameter(f"{out} exists; refusing to overwrite it", param_hint="--out")
    img = _run_user_step(show_frame, ds[index])
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise click.ClickException(f"{out}: cannot write the image (use a .png name)")
    click.echo(f"wrote {out} ({img.shape[1]}x{img.shape[0]}, image id {ds.images[index]['id']})")


_MAP_HELP = "Map a source category to one of ours: NAME=CLASS (CLASS 'none' drops it); repeatable."


@dataset.group("import", short_help="Import COCO, VOC or YOLO datasets, or RGB-D recordings (bags).")
def import_group() -> None:
    """Import COCO or YOLO-segmentation datasets (RGB only; images are not copied), or RGB-D recordings
    (ROS 1 / RealSense .bag, ROS 2 bag folders) as unlabelled datasets."""


@import_group.command("coco", short_help="Convert a COCO json (such as Laboro Tomato) to a tomatovision dataset.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), required=True, help="COCO annotation json.")
@click.option("--images", "image_dir", type=click.Path(file_okay=False), required=True, help="Image folder.")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Output dataset folder.")
@click.option("--split", default=None, help="Split name stored on every image (e.g. train).")
@click.option("--map", "pairs", multiple=True, help=_MAP_HELP)
@click.option("--overwrite", is_flag=True, help="Replace an existing annotations.json in --out.")
@click.option("--lenient", is_flag=True, help="Skip and report bad images/annotations instead of failing.")
def import_coco_cmd(json_path, image_dir, out, split, pairs, overwrite, lenient) -> None:
    """Convert a COCO json (such as Laboro Tomato's) to a tomatovision dataset."""
    from ..data.importers import import_coco

    click.echo(str(_run_user_step(import_coco, json_path, image_dir, out, category_map=_category_map(pairs),
                                  split=split, overwrite=overwrite, strict=not lenient)))


@import_group.command("voc", short_help="Convert a Pascal VOC detection set to a box-only tomatovision dataset.")
@click.argument("root", type=click.Path(file_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Output dataset folder.")
@click.option("--split", default=None, type=click.Choice(["train", "val", "test"]),
              help="Split stored on every image [default: ImageSets/Main/{train,val,test}.txt].")
@click.option("--map", "pairs", multiple=True, help=_MAP_HELP)
@click.option("--overwrite", is_flag=True, help="Replace an existing annotations.json in --out.")
@click.option("--lenient", is_flag=True, help="Skip and report bad annotation files instead of failing.")
def import_voc_cmd(root, out, split, pairs, overwrite, lenient) -> None:
    """Convert a Pascal VOC folder (Annotations/*.xml, JPEGImages/, ImageSets/Main/) to a box-only
    tomatovision dataset: 1-based corners to pixel edges, 'difficult' objects as ignored regions."""
    from ..data.voc import import_voc

    click.echo(str(_run_user_step(import_voc, root, out, category_map=_category_map(pairs), split=split,
                                  overwrite=overwrite, strict=not lenient)))


@import_group.command("yolo", short_help="Convert an ultralytics segmentation dataset to a tomatovision dataset.")
@click.argument("root", type=click.Path(file_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Output dataset folder.")
@click.option("--map", "pairs", multiple=True, help=_MAP_HELP)
@click.option("--overwrite", is_flag=True, help="Replace an existing annotations.json in --out.")
@click.option("--lenient", is_flag=True, help="Skip and report bad images/labels instead of failing.")
def import_yolo_cmd(root, out, pairs, overwrite, lenient) -> None:
    """Convert an ultralytics segmentation dataset (data.yaml, images/, labels/) to a tomatovision dataset."""
    from ..data.yolo import import_yolo_seg

    click.echo(str(_run_user_step(import_yolo_seg, root, out, category_map=_category_map(pairs),
                                  overwrite=overwrite, strict=not lenient)))


@import_group.command("bag", no_args_is_help=True,
                      short_help="Colour, aligned depth and camera_info of a ROS 1/2 bag as an unlabelled dataset.")
@click.argument("bag", metavar="FILE|DIR", type=click.Path())
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Output dataset folder.")
@click.option("--color-topic", default=None,
              help="Colour Image/CompressedImage topic (default: the one named *color*).")
@click.option("--depth-topic", default=None,
              help="Depth Image topic aligned to colour (default: the one named *aligned_depth_to_color*).")
@click.option("--info-topic", default=None, help="CameraInfo of the colour stream (default: beside the colour topic).")
@click.option("--stride", type=click.IntRange(min=1), default=1, show_default=True,
              help="Keep every N-th colour/depth pair.")
@click.option("--start", type=click.FloatRange(min=0), default=None, help="Seconds from the bag's start.")
@click.option("--end", type=click.FloatRange(min=0), default=None, help="Seconds from the bag's start (exclusive).")
@click.option("--max-frames", type=click.IntRange(min=1), default=None, help="Write at most N frames.")
@click.option("--max-skew-ms", type=click.FloatRange(min=0, min_open=True), default=20.0, show_default=True,
              help="Largest colour/depth stamp difference of a pair; colour frames without one are skipped.")
@click.option("--depth-scale", type=click.FloatRange(min=0, max=1, min_open=True), default=None,
              help="Metres per depth unit: for 16-bit depth its unit (default: the RealSense Depth Units option, "
                   "else 0.001), for 32FC1 the stored unit (default 0.0001).")
@click.option("--camera", default=None,
              help="intrinsics.model, e.g. d405 or d435 (depth-noise model; default: the RealSense device name, "
                   "else pinhole).")
@click.option("--split", default=None, help="Split name stored on every image (e.g. test).")
@click.option("--overwrite", is_flag=True, help="Replace a non-empty --out whole.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar.")
def import_bag_cmd(bag, out, color_topic, depth_topic, info_topic, stride, start, end, max_frames, max_skew_ms,
                   depth_scale, camera, split, overwrite, progress) -> None:
    """Import the colour frames of a ROS 1 .bag (RealSense recordings too) or a ROS 2 bag folder with the depth
    frame nearest in time (aligned to colour) and the colour camera_info intrinsics: RGB PNGs, uint16 depth PNGs
    with depth_scale, no labels. Needs the rosbags package."""
    from ..data.bag import RosbagsMissing, import_bag

    if start is not None and end is not None and end <= start:
        raise click.BadParameter(f"--end {end:g} must be after --start {start:g}", param_hint="--end")
    try:
        report = _run_user_step(import_bag, bag, out, color_topic=color_topic, depth_topic=depth_topic,
                                info_topic=info_topic, stride=stride, start=start, end=end, max_frames=max_frames,
                                split=split, depth_scale=depth_scale, max_skew_ms=max_skew_ms, camera=camera,
                                overwrite=overwrite, progress=progress)
    except RosbagsMissing as e:
        raise click.ClickException(str(e)) from None
    click.echo(str(report))


@dataset.group("export")
def export_group() -> None:
    """Export a dataset to other formats."""


@export_group.command("yolo")
@click.argument("dataset_arg", metavar="DIR|CARD")
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Output folder.")
@click.option("--classes", default="fruit,peduncle,main_stem", show_default=True,
              help="Comma-separated, in class-index order.")
@click.option("--split", "splits", multiple=True, help="Only these splits (repeatable); default all.")
@click.option("--copy", is_flag=True, help="Copy images instead of symlinking them.")
@click.option("--overwrite", is_flag=True, help="Write into a folder that already has a data.yaml.")
def export_yolo_cmd(dataset_arg, out, classes, splits, copy, overwrite) -> None:
    """Write the ultralytics segmentation layout with data.yaml (masks -> polygons)."""
    from ..data.yolo import export_yolo_seg

    ds = _open_dataset(dataset_arg)
    names = tuple(c.strip() for c in classes.split(",") if c.strip())
    click.echo(str(_run_user_step(export_yolo_seg, ds, out, classes=names, splits=splits or None, link=not copy,
                                  overwrite=overwrite)))
