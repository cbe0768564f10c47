"""Report sections of the estimator stages (approach, pose, position), each on one mask source."""
from __future__ import annotations

from pathlib import Path

from . import steps
from .context import Ctx
from .section import Row, Section
from .util import ci_of, gallery_frames, pngs


def _per_frame(m: dict, n) -> float | None:
    frames = m.get("n_frames")
    return n / frames if n and frames else None


def _paper(paper: dict, key: str) -> str:
    v = (paper.get("accuracy") or {}).get(key)
    return "-" if v is None else f"{v:.3f}"


def _about(task: str, what: str, masks: str, m: dict, ctx: Ctx) -> str:
    p = m.get("protocol", {})
    return (f"{task}: {what} on {masks} masks, {m.get('dataset') or ctx.data}/{m.get('split') or ctx.split} "
            f"({m.get('n_frames')} frames; {p.get('n_scored')} of {p.get('n_fruits')} fruits scored)")


def _finish(sec: Section, r, root: Path, task: str, masks: str, ctx: Ctx) -> Section:
    sec.images = pngs(root / "estimators" / masks / task)
    sec.frames = gallery_frames(sec.images, getattr(r, "gallery", {}))
    sec.review = ctx.data
    return sec


def approach_section(masks: str, r, root: Path, ctx: Ctx = Ctx()) -> Section:
    """``r``: an ApproachEvaluation."""
    sec = Section(f"approach-{masks}", f"Approach direction (masks: {masks})")
    primary, m = r.primary, r.metrics
    paper = m.get("paper") or {}  # Table 2 of the approach paper: its ellipse method's accuracies
    todo = steps.estimator("approach", ctx.data, ctx.split, masks)
    for name, mm in r.methods.items():
        ours = name != paper.get("method", "ellipse")
        for key in ("I", "II", "III", "mean"):
            val = mm["accuracy"].get(key)
            if name == primary and masks == "gt":
                limit = 0.90 if key == "mean" else 0.85
            elif name == primary and key == "mean":  # end to end on a model's masks (issue 13)
                limit = 0.80
            else:
                limit = None
            n = mm.get("n", {}).get(key)
            sec.rows.append(Row(f"{name}{' (ours)' if ours else ' (paper method)'}: accuracy {key}", val,
                                ci_of(mm.get("ci95"), key), n, _paper(paper, key) if not ours else "-",
                                "" if limit is None else f">= {limit:.2f}", todo=todo,
                                more=ctx.more_frames(_per_frame(m, n)), unit="fruits"))
    sec.text = f"blocked fruits (reported apart): {r.n_blocked}"
    sec.about = _about("approach", f"direction accuracy of {', '.join(r.methods)}", masks, m, ctx)
    return _finish(sec, r, root, "approach", masks, ctx)


def pose_section(masks: str, r, root: Path, ctx: Ctx = Ctx()) -> Section:
    """``r``: a PoseEvaluation."""
    sec = Section(f"pose-{masks}", f"Pose: phi and theta (masks: {masks})")
    primary, m = r.primary, r.metrics
    todo = steps.estimator("pose", ctx.data, ctx.split, masks)
    for mode, mm in r.modes.items():
        for key, limit in (("phi_mae_deg", 3.0), ("theta_mae_deg", 8.0)):
            tgt = f"<= {limit:g}" if mode == primary and masks == "gt" else ""
            sec.rows.append(Row(f"{mode}{' (ours)' if mode in ('conjugate', 'spheroid') else ''}: {key}", mm.get(key),
                                ci_of(mm.get("ci95"), key), mm.get("n_ok"), "not reported", tgt, digits=2, todo=todo,
                                more=ctx.more_frames(_per_frame(m, mm.get("n_ok"))), unit="fruits"))
        if mode == primary:  # flips (phi error > 45 deg) and refusals ("ambiguous") beside the MAE
            sec.rows.append(Row(f"{mode}: flip share (phi error > 45 deg)", mm.get("flip_share"),
                                ci_of(mm.get("ci95"), "flip_share"), mm.get("n_ok"), "not reported", digits=3,
                                unit="fruits"))
            sec.rows.append(Row(f"{mode}: refusal share ('ambiguous')", mm.get("refusal_share"),
                                ci_of(mm.get("ci95"), "refusal_share"), mm.get("n"), "-",
                                "<= 0.10" if masks == "gt" else "", digits=3, todo=todo, unit="fruits"))
            sec.rows.append(Row(f"{mode}: phi_mae_deg, refusals as 90-deg misses", mm.get("phi_mae_refused_as_miss_deg"),
                                ci_of(mm.get("ci95"), "phi_mae_refused_as_miss_deg"),
                                (mm.get("n_ok") or 0) + (mm.get("n_refused") or 0), "-", digits=2, unit="fruits"))
    sec.about = _about("pose", f"phi / theta errors of {', '.join(r.modes)}", masks, m, ctx)
    return _finish(sec, r, root, "pose", masks, ctx)


def position_section(masks: str, r, root: Path, ctx: Ctx = Ctx()) -> Section:
    """``r``: a PositionEvaluation."""
    import pandas as pd

    sec = Section(f"position-{masks}", f"Position (masks: {masks})")
    h, m = r.headline, r.metrics
    prange, paper = r.paper.get("range_mm"), r.paper
    paper_of = f"{paper.get('method')}/{paper.get('region')}"  # the one method/region the paper's Table I reports
    ptxt = f"{prange[0]}-{prange[1]} mm (mean)" if isinstance(prange, (list, tuple)) else "-"
    if h and h.get("best") != paper_of:
        ptxt = "-"
    todo = steps.estimator("position", ctx.data, ctx.split, masks)
    gt = masks == "gt"
    if h:
        rng = h.get("range_m", [0.15, 0.5])
        common, wf = h.get("common") or {}, h.get("with_failures") or {}
        kw = dict(digits=2, todo=todo, unit="fruits")
        if common:  # the two figures side by side: the fruits every method answered, and all with failures
            sec.rows.append(Row(f"best ({h.get('best')}) median error mm, {rng[0]}-{rng[1]} m, fruits every "
                                f"method answered", common.get("median_mm"), ci_of(common.get("ci95"), "median_mm"),
                                common.get("n"), ptxt, "<= 5" if gt else "",
                                more=ctx.more_frames(_per_frame(m, common.get("n"))), **kw))
            sec.rows.append(Row(f"best ({h.get('best')}) median error mm, all fruits, failures ranked worst "
                                f"(failure rate {wf.get('failure_rate') or 0:.3f})", wf.get("median_mm"),
                                ci_of(wf.get("ci95"), "median_mm"), wf.get("n"), "-", **kw))
            sec.rows.append(Row("best: share of fruits located within 10 mm (failures are misses)",
                                wf.get("within_10mm"), ci_of(wf.get("ci95"), "within_10mm"), wf.get("n"), "-",
                                digits=3))
        else:
            sec.rows.append(Row(f"best ({h.get('best')}) median error mm, {rng[0]}-{rng[1]} m", h.get("median_mm"),
                                ci_of(h.get("ci95"), "median_mm"), h.get("n_ok"), ptxt, "<= 5" if gt else "",
                                more=ctx.more_frames(_per_frame(m, h.get("n_ok"))), **kw))
        floor = (f"the error is {h.get('ratio_to_floor') or 0:.1f} x the depth noise floor, so the estimator, not "
                 f"the camera, limits it: see its error by distance with `tomatovision evaluate position --data "
                 f"{ctx.data} --split {ctx.split} --masks {masks} --out reports/position`")
        sec.rows.append(Row("best method / noise floor (median)", h.get("ratio_to_floor"), paper="-",
                            target="<= 1.5" if gt else "", digits=1, todo=floor))
    rows = [{"method/region": name, "median_mm": mm.get("median_mm"), "mean_mm": mm.get("mean_mm"),
             "rmse_mm": mm.get("rmse_mm"), "bias_mm": mm.get("bias_mm"), "n_ok": mm.get("n_ok"),
             "failure_rate": mm.get("failure_rate"), "noise_floor_median_mm": mm.get("noise_floor_median_mm"),
             "paper mean_mm (Table I)": (f"{prange[0]}-{prange[1]}" if name == paper_of and prange else "-")}
            for name, mm in r.methods.items()]
    if rows:
        sec.tables.append(("all methods (all distances)", pd.DataFrame(rows)))
    sec.about = _about("position", f"centre errors of {len(r.methods)} method/region pairs", masks, m, ctx)
    return _finish(sec, r, root, "position", masks, ctx)
