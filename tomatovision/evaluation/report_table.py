"""Plain-text tables of evaluation results (what the CLI prints and ``str(result)`` returns)."""
from __future__ import annotations

import pandas as pd

from ..labels import CATEGORIES


def fmt(value, ci=None, digits: int = 3) -> str:
    """``value [lo, hi]`` with ``digits`` decimals; "-" for a missing value or bound."""
    if value is None:
        return "-"
    s = f"{value:.{digits}f}"
    if ci:  # a bound may be undefined (None): e.g. a with-failures median whose upper bound is a failure
        lo, hi = ("-" if b is None else f"{b:.{digits}f}" for b in ci)
        s += f" [{lo}, {hi}]"
    return s


MIN_N = 10  # fewer observations than this: the figure is flagged "too few" in tables and plots


def n_label(n) -> str:
    """``n=N``, flagged when N is too few for the figure to mean much (the interval says how little)."""
    return f"n={n}" + (", too few" if n is not None and n < MIN_N else "")


def _table(rows: dict[str, dict[str, str]]) -> str:
    df = pd.DataFrame(rows).T.fillna("")
    return df.to_string()


def _header(m: dict) -> str:
    where = ", ".join(f"{k} {m[k]}" for k in ("dataset", "split") if m.get(k))
    s = f"{m['task']} ({where}{', ' if where else ''}masks {m.get('masks')}, {m.get('n_frames')} frames)"
    p = m.get("protocol", {})
    excl = ", ".join(f"{k}: {v}" for k, v in p.get("excluded_by_rule", {}).items())
    s += f"\nscored {p.get('n_scored')} of {p.get('n_fruits')} fruits (excluded {p.get('n_excluded')}; {excl})"
    if "matching" in m:
        mt = m["matching"]
        s += (f"\nmatching: {mt['predicted_fruits']} predicted fruits, {mt['unmatched_predictions']} unmatched "
              f"(IoU >= {mt['iou_threshold']})")
    return s


def format_approach(m: dict) -> str:
    rows = {}
    paper = m.get("paper", {}).get("accuracy", {})
    names = list(m["methods"])
    for key in list(CATEGORIES) + ["mean", "overall"]:
        n = m["methods"][names[0]]["n"].get(key)
        label = f"{key} ({n_label(n)})"
        r = {}
        for name in names:
            mm = m["methods"][name]
            tag = "paper method" if name == "ellipse" else "ours"
            r[f"{name} ({tag})"] = fmt(mm["accuracy"].get(key), mm["ci95"].get(key))
        r["paper Table 2"] = fmt(paper.get(key)) if key in paper else "-"
        rows[label] = r
    rows["failure rate"] = {**{f"{k} ({'paper method' if k == 'ellipse' else 'ours'})":
                               fmt(v["failure_rate"]) for k, v in m["methods"].items()}, "paper Table 2": "-"}
    note = []
    classes = (m.get("model") or {}).get("classes")
    if classes is not None and "peduncle" not in classes:
        note = [f"note: model {m['model'].get('name')!r} predicts no peduncle, so the rule sees none (all 'front')"]
    out = [_header(m), *note, f"blocked fruits (reported apart): {m['protocol'].get('n_blocked')}", "",
           "accuracy [95 % CI: Wilson per category, stratified bootstrap for the mean]", _table(rows)]
    confs = []
    for name, mm in m["methods"].items():
        c = mm["confusion"]
        confs.append(pd.DataFrame(c["matrix"], index=[f"true {t}" for t in c["rows_truth"]],
                                  columns=pd.MultiIndex.from_product([[name], c["cols_pred"]])))
    out += ["", f"confusion matrices (headline method: {m['primary']}):", pd.concat(confs, axis=1).to_string()]
    return "\n".join(out)


def format_pose(m: dict) -> str:
    rows = {}
    for key, label in (("phi_mae_deg", "phi MAE (deg)"), ("phi_median_deg", "phi median"), ("phi_p90_deg", "phi P90"),
                       ("theta_mae_deg", "theta MAE (deg)"), ("theta_median_deg", "theta median"),
                       ("theta_p90_deg", "theta P90")):
        rows[label] = {mode: fmt(v.get(key), v["ci95"].get(key), 2) for mode, v in m["modes"].items()}
        rows[label]["paper"] = "-"
    rows["theta gain (pred/label)"] = {mode: fmt(v.get("theta_gain"), None, 2) for mode, v in m["modes"].items()}
    rows["failure rate"] = {mode: fmt(v.get("failure_rate")) for mode, v in m["modes"].items()}
    rows["n scored / ok"] = {mode: f"{v['n']} / {v['n_ok']}" + (" (too few)" if v["n_ok"] < MIN_N else "")
                             for mode, v in m["modes"].items()}
    for r in rows.values():
        r.setdefault("paper", "-")
    return "\n".join([_header(m), "", "pose errors by theta_mode [95 % bootstrap CI] (the paper reports none)",
                      _table(rows)])


def format_position(m: dict) -> str:
    rows = {}
    for k, v in m["methods"].items():
        h = v["headline"]
        rows[k] = {"median mm": fmt(v["median_mm"], v["ci95"]["median_mm"], 1), "mean mm": fmt(v["mean_mm"], None, 1),
                   "rmse mm": fmt(v["rmse_mm"], None, 1), "bias mm": fmt(v["bias_mm"], None, 1),
                   "fail": fmt(v["failure_rate"], None, 3),
                   f"median {h_range(m)}": fmt(h["median_mm"], h["ci95"]["median_mm"], 1),
                   "floor": fmt(h["noise_floor_median_mm"], None, 2), "x floor": fmt(h["ratio_to_floor"], None, 1)}
    p = m.get("paper", {})
    if p:
        scenes = ", ".join(f"{s} {d['error_mm']}" for s, d in p["scenes"].items())
        rows[f"paper ({p['method']}/{p['region']})"] = {"mean mm": f"{p['range_mm'][0]}-{p['range_mm'][1]}"}
    out = [_header(m), "", f"centre error (mm) [95 % bootstrap CI]; floor = noise floor median in {h_range(m)}",
           _table(rows)]
    if p:
        out.append(f"paper Table I mean error per scene (mm): {scenes}")
    h = m["headline"]
    best = h.get("best")
    if h.get("compare"):
        same = {}
        for k, v in h["compare"].items():
            c, w = v["common"], v["with_failures"]
            same[k] = {f"same fruits median mm (n={h['n_common']})": fmt(c["median_mm"], c["ci95"]["median_mm"], 1),
                       "p90 mm": fmt(c["p90_mm"], None, 1),
                       f"all fruits (n={h['n_in_range']}): fail": fmt(w["failure_rate"], None, 3),
                       "median, failures worst": fmt(w["median_mm"], w["ci95"]["median_mm"], 1),
                       "within 10 mm": fmt(w["within_10mm"], w["ci95"]["within_10mm"], 3),
                       "max mm": fmt(v["max_error_mm"], None, 0),
                       "headline?": "yes" if v["eligible"] else f"no: {v['not_eligible_because']}"}
        out += ["", f"every method on the same fruits ({h_range(m)}; {h['rule']}):", _table(same)]
    if best:
        c, w = h["common"], h["with_failures"]
        out += ["", f"headline ({h_range(m)}): best {best}: median {fmt(c['median_mm'], c['ci95']['median_mm'], 2)} mm"
                    f" over the {c['n']} fruits every method answered; with failures counted ({w['n']} fruits, "
                    f"{fmt(w['failure_rate'], None, 3)} failed): median "
                    f"{fmt(w['median_mm'], w['ci95']['median_mm'], 2)}"
                    f" mm, within 10 mm {fmt(w['within_10mm'], w['ci95']['within_10mm'], 3)}",
                f"    over its own answers: median {fmt(h['median_mm'], h['ci95']['median_mm'], 2)} mm "
                f"({n_label(h['n_ok'])}), noise floor {fmt(h['noise_floor_median_mm'], None, 2)} mm, "
                f"ratio {fmt(h['ratio_to_floor'], None, 2)}"]
        bins = {b: {"n": n_label(v["n"]), "median mm": fmt(v["median_mm"], v["ci95"]["median_mm"], 1),
                    "bias mm": fmt(v["bias_mm"], None, 1), "floor mm": fmt(v["noise_floor_median_mm"], None, 2),
                    "fail": fmt(v["failure_rate"], None, 3)} for b, v in m["methods"][best]["by_distance"].items()}
        out += [f"{best} by distance (m):", _table(bins)]
    return "\n".join(out)


def h_range(m: dict) -> str:
    lo, hi = m["headline"]["range_m"]
    return f"{lo:g}-{hi:g} m"


def format_result(result) -> str:
    m = result.metrics
    return {"approach": format_approach, "pose": format_pose, "position": format_position}[m["task"]](m)
