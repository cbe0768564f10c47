"""Ship a trained checkpoint: copy it to ``weights/``, pick its operating threshold on the validation split
(the lowest fruit score threshold whose precision reaches ``target_precision``; the soft-gripper paper
reports 96 %), score it on the test split, and write its manifest entry (sha256, classes, data, metrics)."""
from __future__ import annotations

import json
from pathlib import Path

from ..engine.frames import open_run_dataset
from ..engine.options import EngineOptions
from ..data.cards import resolve
from ..evaluation.coco import evaluate_model
from ..metrics.precision_recall import curve_threshold
from ..models import get, model_class
from ..models import weights as W
from ..outputs import write_atomic
from ..paths import cache_root, file_sha256, is_plain_name
from . import PACK_SUFFIX, annotations_sha256
from .yolo_seg import TRAIN_META


def threshold_from_curve(curve: dict, target: float, default: float = 0.5) -> float:
    """The lowest score whose precision is >= ``target`` on a ``pr_curve`` dict (``default`` if none)."""
    thr = curve_threshold(curve, target)
    return default if thr is None else float(thr)


def summary(m: dict) -> dict:
    """The numbers a manifest entry keeps from a ``metrics.json``."""
    out = {t: {"AP": m[t]["AP"], "AP50": m[t]["AP50"], "AP75": m[t]["AP75"],
               "per_class": {c: {"AP": v["AP"], "AP50": v["AP50"]} for c, v in m[t]["per_class"].items()}}
           for t in ("bbox", "segm")}
    op = m["operating_point"]
    out["operating_point"] = {"threshold": op["threshold"], "iou_type": op["iou_type"],
                              "precision": op["per_class"].get("fruit", op["all"])["precision"],
                              "recall": op["per_class"].get("fruit", op["all"])["recall"]}
    if "fruit_by_ripeness" in m and "red" in m["fruit_by_ripeness"]:
        out["red_fruit"] = {t: m["fruit_by_ripeness"]["red"][t]["AP50"] for t in ("bbox", "segm")}
    out["latency_ms_median"] = m["latency_ms"]["median"]
    out["latency_device"] = m["latency_ms"]["device"]
    out["split"] = m["dataset"]["split"]
    return out


def run_record(checkpoint: Path) -> dict:
    """The ``train_meta.json`` a ``train yolo-seg`` run writes beside its ``model.pt`` (with the run's training
    time from ultralytics' ``results.csv``); {} when there is none."""
    f = Path(checkpoint).parent / TRAIN_META
    if not f.is_file():
        return {}
    rec = json.loads(f.read_text())
    t = ultralytics_train_time(f.parent)
    if t is not None:
        rec["train_time_s"] = t
    return rec


def ultralytics_train_time(folder: Path) -> float | None:
    """Seconds an ultralytics run in ``<folder>/run`` trained (its ``results.csv``, cumulative column
    ``time``); None without one."""
    import csv

    results_csv = Path(folder) / "run" / "results.csv"
    if not results_csv.is_file():
        return None
    rows = list(csv.DictReader(results_csv.open()))
    return round(float(rows[-1]["time"]), 1) if rows and "time" in rows[-1] else None


def recipe(meta: dict) -> dict:
    """Data, split, training time, full command (every resumed run joined with ``&&``) and initial stage, as
    a checkpoint's meta or a run's ``train_meta.json`` records them."""
    cmds = [meta.get("command") or ""] + list(meta.get("resume_commands") or [])
    return {"dataset": meta.get("dataset"), "split": meta.get("split"), "train_time_s": meta.get("train_time_s"),
            "command": " && ".join(c for c in cmds if c), "init_weights": init_stage(meta.get("init_weights"))}


def init_stage(path: str | dict | None) -> dict | None:
    """What a fine-tune started from: the file's sha256 and the recipe recorded for it (its run folder's
    ``train_meta.json``, else a tomatovision checkpoint's meta), so the manifest keeps the whole chain.
    None when trained from scratch. A record that is already ``{file, sha256}`` is read by its file."""
    if isinstance(path, dict):
        path = path.get("file")
    if not path:
        return None
    p = Path(path)
    if not p.is_file():
        return {"file": str(path), "sha256": None, "note": "file no longer present"}
    stage: dict = {"file": str(path), "sha256": file_sha256(p)}
    meta = run_record(p)
    if not meta:
        try:
            ck = W.load_torch(p)
        except W.WeightsError:  # not a plain torch checkpoint and no run record: the file's hash is all we know
            ck = {}
        meta = ck if isinstance(ck, dict) and ck.get("format") == W.CHECKPOINT_FORMAT else {}
    if meta:
        stage.update(recipe(meta))
    return stage


def total_time(seconds: float | None, init: dict | None) -> float | None:
    """Training seconds of this stage plus every stage it started from (None if any is unknown)."""
    if seconds is None:
        return None
    if init is None:
        return round(float(seconds), 1)
    rest = total_time(init.get("train_time_s"), init.get("init_weights"))
    return None if rest is None else round(float(seconds) + rest, 1)


def licences(trained_on: str, architecture: str) -> dict:
    """What the checkpoint's data and pretrained weights allow: each training card's licence (a real card's
    ``source.licence``; generated cards are the project's own renders) and the pretrained backbone's."""
    from ..data.cards import read_card
    from ..data.errors import DatasetError

    out: dict = {"data": {}}
    for c in trained_on.split(","):
        try:
            card = read_card(c)
        except DatasetError:
            out["data"][c] = "not a card: see the dataset's own terms"
            continue
        src = card.get("source")
        out["data"][c] = (f"{src.get('licence')} ({src.get('url')})" if isinstance(src, dict) else
                          "generated by tomatovision (synthetic renders, the project's own)")
    if "efficientnet" in architecture:
        from ..models.backbones import LICENCE

        out["pretrained"] = LICENCE
    return out


def publish(model: str, checkpoint: str | Path, name: str, data: str = "tomato-synth-v1",
            task: str = "detection", input_size: int | None = None, target_precision: float = 0.96,
            eval_dir: str | Path | None = None, default: bool = True, progress: bool = False,
            train_data: str | None = None, also: tuple[str, ...] = (), workers: int = 1) -> dict:
    """Copy ``checkpoint`` to ``weights/<name>.pt`` and write its manifest entry; returns the entry.

    ``data`` is the benchmark it is scored on (threshold on val, metrics on test); ``train_data`` the data it
    was trained on (default: the checkpoint's own record, else ``data``; several joined by commas); ``also``:
    more datasets whose test split is scored at the same threshold (``metrics_also``)."""
    model_class(model)  # validates the name
    if not is_plain_name(name):
        raise W.WeightsError(f"--name {name!r}: a weights name is letters, digits, '.', '_' and '-' (it names "
                             f"the file weights/<name>.pt; no folder, no '..')")
    src = Path(checkpoint)
    if not src.is_file():
        raise W.WeightsError(f"{src}: checkpoint not found")
    # everything is read and checked before anything in weights/ changes: the checkpoint itself (loaded from
    # where it is: zip CRCs, kind, classes), then the datasets and their splits
    m = get(model, weights=src)
    names = (data, *also)
    opened = [open_run_dataset(d) for d in names]  # every dataset is there, opened once for the run...
    for d, o in zip(names, opened):  # ...with the splits it is scored on (the scoring reads and checks the images)
        for sp in (("val", "test") if d == data else ("test",)):
            o.whole.split(sp)  # DatasetError naming the missing split
    opts = EngineOptions(workers=workers)
    wdir = W.writable_dir()
    dst = wdir / f"{name}.pt"
    eval_dir = Path(eval_dir or cache_root() / "eval" / name)
    val = evaluate_model(m, opened[0], "val", eval_dir / "val", task=task, progress=progress, options=opts)
    cls = "fruit" if "fruit" in val["pr_curves"] else next(iter(val["pr_curves"]))
    thr = threshold_from_curve(val["pr_curves"][cls], target_precision)
    test = evaluate_model(m, opened[0], "test", eval_dir / "test", task=task, threshold=thr, progress=progress,
                          options=opts)
    more = {str(d): summary(evaluate_model(m, o, "test", eval_dir / f"test-{Path(str(d)).name}", task=task,
                                           threshold=thr, progress=progress, options=opts))
            for d, o in zip(also, opened[1:])}
    meta = getattr(m, "meta", None) or run_record(src)
    rec = recipe(meta)
    cmd_file = src.parent / "command.txt"
    command = rec["command"] or (cmd_file.read_text().strip() if cmd_file.is_file() else "")
    train_time = rec["train_time_s"]
    if train_time is None:
        train_time = ultralytics_train_time(src.parent)
    trained_on = str(train_data or rec["dataset"] or data)
    init = rec["init_weights"]
    wdir.mkdir(parents=True, exist_ok=True)
    digest = file_sha256(src)
    if src.resolve() != dst.resolve():  # written beside, then renamed: never a half-copied checkpoint
        write_atomic(dst, src.read_bytes())
    entry = {"name": name, "model": model, "file": dst.name,
             "architecture": meta.get("architecture") or f"yolov8{getattr(m, 'size', 'n')}-seg",
             "classes": list(m.classes), "input_size": int(input_size or meta.get("min_size") or getattr(m, "imgsz", 0)),
             "dataset": {"card": trained_on, "split": rec["split"] or "train",
                         "annotations_sha256": annotations_sha256(
                             [Path(c) if c.endswith(PACK_SUFFIX) else resolve(c) for c in trained_on.split(",")])},
             "evaluated_on": {"card": str(data), "threshold_split": "val", "metrics_split": "test",
                              "annotations_sha256": file_sha256(resolve(data) / "annotations.json")},
             "init_weights": init,
             "licences": licences(trained_on, meta.get("architecture") or ""),
             "command": command, "sha256": digest, "size_bytes": dst.stat().st_size,
             "score_threshold": thr, "threshold_rule": f"lowest val {cls} score with precision >= {target_precision}",
             "train_time_s": train_time, "train_time_total_s": total_time(train_time, init),
             "trained_with": {"device": meta.get("device"), "threads": meta.get("threads")},
             "metrics": {"test": summary(test), "val": summary(val)},
             **({"metrics_also": {k: {"test": v} for k, v in more.items()}} if more else {}),
             "default": default}
    write_atomic(wdir / f"{name}.metrics.json",
                 json.dumps({k: v for k, v in test.items() if k != "pr_curves"}, indent=1).encode())
    W.write_entry(entry)  # replaces an entry of the same name (atomically)
    return entry
