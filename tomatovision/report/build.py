"""Turn a run's result objects (tomatovision.pipeline.RunResult) into report sections, ``index.html`` and the
terminal summary."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from .html import provenance_lines, render_html
from .section import Row, Section
from .text import render_text

APPROACH_PAPER = {"I": 0.800, "II": 0.600, "III": 0.933, "mean": 0.777}
MAX_IMAGES = 8


def _pngs(folder: Path, names: tuple[str, ...] = ()) -> list[Path]:
    if not folder.is_dir():
        return []
    found = sorted(folder.rglob("*.png"))
    if names:
        found = [p for p in found if any(n in p.stem for n in names)]
    return found[:MAX_IMAGES]


def _ci(d: dict | None, key: str):
    v = (d or {}).get(key)
    ok = isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)
    return tuple(v) if ok else None


def models_section(models_by_task: dict, root: Path) -> Section:
    """``models_by_task[task][name]``: a CocoResult, or {"skipped": reason}."""
    sec = Section("models", "Models: COCO metrics (test split)")
    rows, vis_rows = [], []
    for task, models in models_by_task.items():
        for name, r in models.items():
            if isinstance(r, dict):
                sec.rows.append(Row(f"{name}: skipped", None, paper=r.get("skipped", "")[:60]))
                continue
            op = r.operating_point.get("all", {})
            for iou in ("bbox", "segm"):
                for cls, pc in r.per_class(iou).items():
                    rows.append({"model": name, "task": task, "iou": iou, "class": cls, "AP": pc.get("AP"),
                                 "AP50": pc.get("AP50"), "AP75": pc.get("AP75")})
            fruit_ap50 = r.per_class("bbox" if task == "detection" else "segm").get("fruit", {})
            tgt = {"faster-rcnn": ">= 0.90", "yolo-seg": ">= 0.90", "unet-seg": ">= 0.90"}.get(name, "")
            val = fruit_ap50.get("AP50")
            sec.rows.append(Row(f"{name}: fruit {'box' if task == 'detection' else 'mask'} AP50", val,
                                n=fruit_ap50.get("n_gt"), target=tgt,
                                met=(val >= 0.90) if tgt and val is not None else None))
            paper_p, paper_r = ("0.96", "0.74") if name == "faster-rcnn" else ("-", "-")
            for k, paper, t in (("precision", paper_p, 0.96), ("recall", paper_r, 0.90)):
                v = op.get(k)
                sec.rows.append(Row(f"{name}: {k} @ {op.get('threshold')}", v, paper=paper,
                                    target=f">= {t}" if name == "faster-rcnn" else "",
                                    met=(v >= t) if name == "faster-rcnn" and v is not None else None))
            if name in ("yolo-seg", "two-stage", "stem-seg", "unet-seg"):
                ped = r.per_class("segm").get("peduncle", {}).get("AP50")
                sec.rows.append(Row(f"{name}: peduncle mask AP50", ped, target=">= 0.50",
                                    met=None if ped is None else ped >= 0.5))
            for b, d in r.operating_point.get("fruit_recall_by_visibility", {}).items():
                vis_rows.append({"model": name, "visible fraction": b, "fruit recall": d["recall"], "n": d["n_gt"]})
            lat = r.latency
            sec.rows.append(Row(f"{name}: latency ms/image (median; {lat.get('device')}, {lat.get('threads')} "
                                f"threads, image {lat.get('image_hw')})", lat.get("median"), n=lat.get("n"), digits=1))
    if rows:
        sec.tables.append(("AP per model, IoU type and class", pd.DataFrame(rows)))
    if vis_rows:
        sec.tables.append(("Fruit recall at the operating point by visible fraction", pd.DataFrame(vis_rows)))
    sec.images = _pngs(root / "models", ("pr_curves", "confusion"))
    return sec


REAL_TARGET = 0.85  # issue 21: box AP50 on the real card's (de-duplicated) test split


def real_section(real: dict, root: Path) -> Section:
    """``real[name]``: a CocoResult with ``metrics["real"]`` (tomatovision.evaluation.real), or {"skipped": why}."""
    sec = Section("real", "Real photos: fruit boxes (box IoU 0.5)")
    rows = []
    for name, r in real.items():
        if isinstance(r, dict):
            sec.rows.append(Row(f"{name}: skipped", None, paper=r.get("skipped", "")[:60]))
            continue
        x = r.metrics["real"]
        ap = x["box_ap50"]
        sec.rows.append(Row(f"{name}: fruit box AP50 ({x['data']}/{x['split']})", ap["value"], ci=_ci(ap, "ci95"),
                            n=ap["n_images"], target=f">= {REAL_TARGET}",
                            met=None if ap["value"] is None else ap["value"] >= REAL_TARGET))
        rp = x["recall_at_precision"]
        sec.rows.append(Row(f"{name}: recall at precision >= {rp['precision']:.2f} (score >= {rp['threshold']})",
                            rp["recall"], n=r.metrics["bbox"]["n_gt"]))
        op = r.operating_point.get("all", {})
        rows.append({"model": name, "box AP50": ap["value"], "AP50 95% CI": ap["ci95"], "AP": r.metrics["bbox"]["AP"],
                     "APs": r.metrics["bbox"]["APs"], "threshold": r.operating_point.get("threshold"),
                     "precision": op.get("precision"), "recall": op.get("recall"), "images": ap["n_images"],
                     "fruits": r.metrics["bbox"]["n_gt"]})
    if rows:
        sec.tables.append(("Fruit models on real photos (operating point: the model's own threshold)",
                           pd.DataFrame(rows)))
    sec.text = ("Boxes only: the real card has no masks, so every model is scored on box IoU (a segmentation "
                "model's boxes are its masks' boxes). Interval: percentile, photos resampled. Gallery: the photos "
                "with the most missed fruit (red: missed, green: found, yellow: false).")
    sec.images = _pngs(root / "real", ("pr_curves", "misses"))
    return sec


def approach_section(masks: str, r, root: Path) -> Section:
    """``r``: an ApproachEvaluation."""
    sec = Section(f"approach-{masks}", f"Approach direction (masks: {masks})")
    primary = r.primary
    for name, mm in r.methods.items():
        ours = name not in ("ellipse",)
        for key in ("I", "II", "III", "mean"):
            val = mm["accuracy"].get(key)
            if name == primary and masks == "gt":
                limit = 0.90 if key == "mean" else 0.85
            elif name == primary and key == "mean":  # end to end on a model's masks (issue 13)
                limit = 0.80
            else:
                limit = None
            tgt = "" if limit is None else f">= {limit:.2f}"
            met = None if limit is None or val is None else val >= limit
            sec.rows.append(Row(f"{name}{' (ours)' if ours else ' (paper method)'}: accuracy {key}", val,
                                _ci(mm.get("ci95"), key), mm.get("n", {}).get(key),
                                f"{APPROACH_PAPER[key]:.3f}", tgt, met))
    sec.text = f"blocked fruits (reported apart): {r.n_blocked}"
    sec.images = _pngs(root / "estimators" / masks / "approach")
    return sec


def pose_section(masks: str, r, root: Path) -> Section:
    """``r``: a PoseEvaluation."""
    sec = Section(f"pose-{masks}", f"Pose: phi and theta (masks: {masks})")
    primary = r.primary
    for mode, mm in r.modes.items():
        for key, limit in (("phi_mae_deg", 3.0), ("theta_mae_deg", 8.0)):
            val = mm.get(key)
            tgt = f"<= {limit:g}" if mode == primary and masks == "gt" else ""
            sec.rows.append(Row(f"{mode}{' (ours)' if mode in ('conjugate', 'spheroid') else ''}: {key}", val,
                                _ci(mm.get("ci95"), key), mm.get("n_ok"), "not reported", tgt,
                                None if not tgt or val is None else val <= limit, digits=2))
    sec.images = _pngs(root / "estimators" / masks / "pose")
    return sec


def position_section(masks: str, r, root: Path) -> Section:
    """``r``: a PositionEvaluation."""
    sec = Section(f"position-{masks}", f"Position (masks: {masks})")
    h = r.headline
    paper = r.paper
    prange = paper.get("range_mm")
    ptxt = f"{prange[0]}-{prange[1]} mm" if isinstance(prange, (list, tuple)) else "-"
    if h:
        rng = h.get("range_m", [0.15, 0.5])
        val = h.get("median_mm")
        common, wf = h.get("common") or {}, h.get("with_failures") or {}
        if common:  # the two figures side by side: the fruits every method answered, and all with failures
            val = common.get("median_mm")
            sec.rows.append(Row(f"best ({h.get('best')}) median error mm, {rng[0]}-{rng[1]} m, fruits every "
                                f"method answered", val, _ci(common.get("ci95"), "median_mm"), common.get("n"), ptxt,
                                "<= 5" if masks == "gt" else "",
                                None if masks != "gt" or val is None else val <= 5, digits=2))
            sec.rows.append(Row(f"best ({h.get('best')}) median error mm, all fruits, failures ranked worst "
                                f"(failure rate {wf.get('failure_rate') or 0:.3f})", wf.get("median_mm"),
                                _ci(wf.get("ci95"), "median_mm"), wf.get("n"), "-", digits=2))
            sec.rows.append(Row("best: share of fruits located within 10 mm (failures are misses)",
                                wf.get("within_10mm"), _ci(wf.get("ci95"), "within_10mm"), wf.get("n"), "-",
                                digits=3))
        else:
            sec.rows.append(Row(f"best ({h.get('best')}) median error mm, {rng[0]}-{rng[1]} m", val,
                                _ci(h.get("ci95"), "median_mm"), h.get("n_ok"), ptxt,
                                "<= 5" if masks == "gt" else "", None if masks != "gt" or val is None else val <= 5,
                                digits=2))
        ratio = h.get("ratio_to_floor")
        sec.rows.append(Row("best method / noise floor (median)", ratio, paper="-",
                            target="<= 1.5" if masks == "gt" else "",
                            met=None if masks != "gt" or ratio is None else ratio <= 1.5, digits=1))
    rows = []
    for name, mm in r.methods.items():
        rows.append({"method/region": name, "median_mm": mm.get("median_mm"), "mean_mm": mm.get("mean_mm"),
                     "rmse_mm": mm.get("rmse_mm"), "bias_mm": mm.get("bias_mm"), "n_ok": mm.get("n_ok"),
                     "failure_rate": mm.get("failure_rate"), "noise_floor_median_mm": mm.get("noise_floor_median_mm")})
    if rows:
        sec.tables.append(("all methods (all distances)", pd.DataFrame(rows)))
    sec.images = _pngs(root / "estimators" / masks / "position")
    return sec


def control_section(control: dict, root: Path) -> Section:
    """``control[controller][perception]``: a ControlResult."""
    sec = Section("control", "Control: harvest success in the kinematic simulation")
    rows = []
    for ctrl, per in control.items():
        for perception, res in per.items():
            r = res.metrics
            paper = res.paper
            ptxt = "-"
            if "overall" in paper:
                ptxt = f"{paper['overall'].get('paper')}"
            elif "by_placement" in paper:
                ptxt = ", ".join(f"{v}: {d.get('paper_hits')}" for v, d in paper["by_placement"].items()
                                 if d.get("paper_hits"))
            tgt = ">= 0.96" if ctrl == "hvsc-fuzzy" and perception == "oracle" else ""
            sr = res.success_rate
            sec.rows.append(Row(f"{ctrl} / {perception}: success rate", sr, res.ci95, res.n, ptxt,
                                tgt, None if not tgt else sr >= 0.96))
            rows.append({"controller": ctrl, "perception": perception, "success_rate": sr, "n": r.get("n"),
                         "mean_time_s": r.get("mean_time_s"), "failures": r.get("failures"),
                         "episodes_per_min": r.get("episodes_per_min")})
    if rows:
        sec.tables.append(("per controller", pd.DataFrame(rows)))
    sec.images = _pngs(root / "control")
    return sec


def build_sections(run: dict, results, root: Path) -> list[Section]:
    """Sections from the run record and its :class:`~tomatovision.pipeline.RunResult`."""
    secs: list[Section] = []
    if results.models:
        secs.append(models_section(results.models, root))
    if getattr(results, "real", None):
        secs.append(real_section(results.real, root))
    makers = {"approach": approach_section, "pose": pose_section, "position": position_section}
    for masks, per in results.estimators.items():
        for task in ("approach", "pose", "position"):
            if task in per:
                secs.append(makers[task](masks, per[task], root))
    if results.control:
        secs.append(control_section(results.control, root))
    for stage, err in run.get("errors", {}).items():
        secs.append(Section(stage, f"{stage} (failed)", failed=err))
    return secs


def build_report(root: Path, run: dict, results) -> str:
    """Write ``index.html`` into ``root``; return the terminal summary."""
    secs = build_sections(run, results, Path(root))
    (Path(root) / "index.html").write_text(render_html("tomatovision evaluation report", run, secs))
    facts, warns = provenance_lines(run)
    return "\n".join([*(f"warning: {w}" for w in warns), *facts, "", render_text(secs)]).lstrip("\n")
