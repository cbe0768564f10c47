"""Turn a run's result objects (tomatovision.pipeline.RunResult) into report sections, ``index.html`` and the
terminal summary."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from . import steps
from .context import Ctx, run_context
from .control import control_section
from .estimators import approach_section, pose_section, position_section
from .html import provenance_lines, render_html
from .section import Row, Section
from .summary import render_summary_text, summarise
from .text import render_text
from .util import ci_of, pngs

AP50_TARGETS = {"faster-rcnn": 0.90, "yolo-seg": 0.90, "unet-seg": 0.90}
FRCNN_PAPER = {"precision": ("0.96", 0.96), "recall": ("0.74", 0.90)}  # (the paper's figure, our target)
REAL_TARGET = 0.85  # issue 21: box AP50 on the real card's (de-duplicated) test split


def _skipped(name: str, why: str) -> Row:
    return Row(f"{name}: skipped ({why})", None)


def models_section(models_by_task: dict, root: Path, ctx: Ctx = Ctx()) -> Section:
    """``models_by_task[task][name]``: a CocoResult, or {"skipped": reason}."""
    sec = Section("models", "Models: COCO metrics (test split)")
    rows, vis_rows, names, n_images = [], [], [], None
    for task, models in models_by_task.items():
        for name, r in models.items():
            if isinstance(r, dict):
                sec.rows.append(_skipped(name, r.get("skipped", "")))
                continue
            names.append(name)
            n_images = r.metrics.get("dataset", {}).get("n_images", n_images)
            op = r.operating_point.get("all", {})
            for iou in ("bbox", "segm"):
                for cls, pc in r.per_class(iou).items():
                    rows.append({"model": name, "task": task, "iou": iou, "class": cls, "AP": pc.get("AP"),
                                 "AP50": pc.get("AP50"), "AP75": pc.get("AP75")})
            fruit_ap50 = r.per_class("bbox" if task == "detection" else "segm").get("fruit", {})
            limit = AP50_TARGETS.get(name)
            more = ctx.more_frames(None)
            sec.rows.append(Row(f"{name}: fruit {'box' if task == 'detection' else 'mask'} AP50",
                                fruit_ap50.get("AP50"), n=fruit_ap50.get("n_gt"),
                                target="" if limit is None else f">= {limit:.2f}",
                                todo=steps.train_model(name, ctx.data), more=more, unit="images"))
            for k, (paper, t) in FRCNN_PAPER.items():
                ours = name == "faster-rcnn"
                todo = (f"pick another score threshold from the PR curve below (models/{task}-{name}/pr_curves.png), "
                        f"or {steps.train_model(name, ctx.data)}")
                sec.rows.append(Row(f"{name}: {k} @ {op.get('threshold')}", op.get(k), paper=paper if ours else "-",
                                    target=f">= {t}" if ours else "", todo=todo))
            if name in ("yolo-seg", "two-stage", "stem-seg", "unet-seg"):
                ped = r.per_class("segm").get("peduncle", {})
                sec.rows.append(Row(f"{name}: peduncle mask AP50", ped.get("AP50"), n=ped.get("n_gt"),
                                    target=">= 0.50", todo=steps.train_model(name, ctx.data, " (peduncles)")))
            for b, d in r.operating_point.get("fruit_recall_by_visibility", {}).items():
                vis_rows.append({"model": name, "visible fraction": b, "fruit recall": d["recall"], "n": d["n_gt"]})
            lat = r.latency
            sec.rows.append(Row(f"{name}: latency ms/image (median; {lat.get('device')}, {lat.get('threads')} "
                                f"threads, image {lat.get('image_hw')})", lat.get("median"), n=lat.get("n"), digits=1))
    if rows:
        sec.tables.append(("AP per model, IoU type and class", pd.DataFrame(rows)))
    if vis_rows:
        sec.tables.append(("Fruit recall at the operating point by visible fraction", pd.DataFrame(vis_rows)))
    sec.images = pngs(root / "models", ("pr_curves", "confusion"))
    if names:
        sec.about = f"models: COCO AP of {', '.join(names)} on {ctx.data}/{ctx.split} ({n_images} images)"
    return sec


def real_section(real: dict, root: Path, ctx: Ctx = Ctx()) -> Section:
    """``real[name]``: a CocoResult with ``metrics["real"]`` (tomatovision.evaluation.real), or {"skipped": why}."""
    sec = Section("real", "Real photos: fruit boxes (box IoU 0.5)")
    rows, names, where = [], [], ""
    for name, r in real.items():
        if isinstance(r, dict):
            sec.rows.append(_skipped(name, r.get("skipped", "")))
            continue
        x = r.metrics["real"]
        ap = x["box_ap50"]
        names.append(name)
        where, sec.review = f"{x['data']}/{x['split']} ({ap['n_images']} photos)", x["data"]
        sec.rows.append(Row(f"{name}: fruit box AP50 ({x['data']}/{x['split']})", ap["value"], ci=ci_of(ap, "ci95"),
                            n=ap["n_images"], target=f">= {REAL_TARGET}", unit="photos",
                            todo=steps.train_model(name, x["data"], " (real photos: `tomatovision dataset import voc "
                                                                   "DIR --out DATA` brings in labelled ones)"),
                            more=lambda n, d=x["data"]: f"label about {n} real photos (`tomatovision review {d}`)"))
        rp = x["recall_at_precision"]
        sec.rows.append(Row(f"{name}: recall at precision >= {rp['precision']:.2f} (score >= {rp['threshold']})",
                            rp["recall"], n=r.metrics["bbox"]["n_gt"]))
        op = r.operating_point.get("all", {})
        rows.append({"model": name, "box AP50": ap["value"], "AP50 95% CI": ap["ci95"], "AP": r.metrics["bbox"]["AP"],
                     "APs": r.metrics["bbox"]["APs"], "threshold": r.operating_point.get("threshold"),
                     "precision": op.get("precision"), "recall": op.get("recall"), "images": ap["n_images"],
                     "fruits": r.metrics["bbox"]["n_gt"]})
        if x.get("gallery") and x.get("gallery_frames") is not None:
            sec.frames[root / "real" / name / x["gallery"]] = list(x["gallery_frames"])
    if rows:
        sec.tables.append(("Fruit models on real photos (operating point: the model's own threshold)",
                           pd.DataFrame(rows)))
    sec.text = ("Boxes only: the real card has no masks, so every model is scored on box IoU (a segmentation "
                "model's boxes are its masks' boxes). Interval: percentile, photos resampled. Gallery: the photos "
                "with the most missed fruit (red: missed, green: found, yellow: false).")
    sec.images = pngs(root / "real", ("pr_curves", "misses"))
    sec.frames = {p: ids for p, ids in sec.frames.items() if p in sec.images}
    if names:
        sec.about = f"real photos: fruit box AP50 of {', '.join(names)} on {where}"
    return sec


def build_sections(run: dict, results, root: Path) -> list[Section]:
    """Sections from the run record and its :class:`~tomatovision.pipeline.RunResult`."""
    ctx = run_context(run)
    secs: list[Section] = []
    if results.models:
        secs.append(models_section(results.models, root, ctx))
    if getattr(results, "real", None):
        secs.append(real_section(results.real, root, ctx))
    makers = {"approach": approach_section, "pose": pose_section, "position": position_section}
    for masks, per in results.estimators.items():
        for task in ("approach", "pose", "position"):
            if task in per:
                secs.append(makers[task](masks, per[task], root, ctx))
    if results.control:
        secs.append(control_section(results.control, root))
    for stage, err in run.get("errors", {}).items():
        secs.append(Section(stage, f"{stage} (failed)", failed=err))
    return secs


def n_frames(results) -> int | None:
    """How many frames of the run's split the frame stages read (None without a frame stage)."""
    for per in results.estimators.values():
        for r in per.values():
            if r.metrics.get("n_frames"):
                return r.metrics["n_frames"]
    for models in results.models.values():
        for r in models.values():
            if not isinstance(r, dict):
                return r.metrics.get("dataset", {}).get("n_images")
    return None


def build_report(root: Path, run: dict, results) -> str:
    """Write ``index.html`` into ``root``; return the terminal summary (summary box first, then every row)."""
    from ..outputs import write_atomic

    secs = build_sections(run, results, Path(root))
    summary = summarise(run, secs, n_frames(results))
    page = render_html("tomatovision evaluation report", run, secs, summary)
    write_atomic(Path(root) / "index.html", page.encode("utf-8"))
    facts, warns = provenance_lines(run)
    return "\n".join([*(f"warning: {w}" for w in warns), *facts, "", render_summary_text(summary), "",
                      render_text(secs)]).lstrip("\n")
