"""The control stage's report section: success and median harvest time per controller and perception (with
intervals), which controllers the intervals tell apart, each failure's cause and which perception error costs
the most harvests; the paper's figure only on the controller it reports."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from . import steps
from .section import Row, Section
from .util import pngs

TARGET = ("hvsc-fuzzy", "oracle", 0.96)  # (controller, perception, success rate): the first paper's 96.25 %


def paper_text(ctrl: str, paper: dict) -> str:
    """The paper's figure for ``ctrl`` ("-" where the paper reports none for it)."""
    if paper.get("controller", ctrl) != ctrl:
        return "-"
    if isinstance(paper.get("overall"), dict) and paper["overall"].get("paper") is not None:
        return f"{paper['overall']['paper']}"
    hits = {v: d.get("paper_hits") for v, d in (paper.get("by_placement") or {}).items() if d.get("paper_hits")}
    return ", ".join(f"{v} {h[0]}/{h[1]}" for v, h in hits.items()) or "-"


def perception_label(perception: str) -> str:
    """"model:NAME" -> "NAME in the loop"; oracle / estimators as they are."""
    return f"{perception.split(':', 1)[1]} in the loop" if perception.startswith("model:") else perception


def _cli_args(perception: str, m: dict) -> str:
    """The ``evaluate control`` options that repeat a row (perception, mode, model, conditions)."""
    if perception.startswith("model:"):
        args = f"estimators --mode render --model {perception.split(':', 1)[1]}"
    else:
        args = perception + (" --mode render" if m.get("mode") == "render" else "")
    return args + (" --conditions greenhouse" if m.get("conditions") == "greenhouse" else "")


def all_perfect_note(rows: list[dict]) -> str:
    """A note when every controller (two or more) scored 1.000: the trials cannot tell them apart."""
    if len({r["controller"] for r in rows}) < 2 or any(r["success_rate"] != 1.0 for r in rows):
        return ""
    lows = min(r["ci_low"] for r in rows)
    names = list(dict.fromkeys(r["controller"] for r in rows))
    return (f"every controller scored 1.000 (95 % lower bounds down to {lows:.3f}): these trials are too easy to "
            f"tell them apart. Harder trials, for each of {', '.join(names)}: `tomatovision evaluate control "
            f"--controller {names[0]} --conditions greenhouse --trials 100 --out reports/{names[0]}-greenhouse` "
            f"(a swinging truss, a moving leaf, depth holes, a time limit), or `--sweep noise --sweep handeye "
            f"--keep-path-occluders`.")


def separated(rows: list[dict], lo: str = "ci_low", hi: str = "ci_high") -> list:
    """Pairs (a, b) of rows whose intervals do not overlap, a's above b's."""
    return [(a, b) for a in rows for b in rows
            if a is not b and None not in (a.get(lo), b.get(hi)) and a[lo] > b[hi]]


def _grouped(pairs, key: int) -> dict:
    out: dict = {}
    for p in pairs:
        out.setdefault(p[key]["controller"], (p[key], []))[1].append(p[1 - key])
    return out


def separation_text(rows: list[dict]) -> str:
    """Which controllers the success and time intervals tell apart, per perception and scenario set."""
    parts = []
    for g in dict.fromkeys((r["perception"], r.get("set")) for r in rows):
        sub = [r for r in rows if (r["perception"], r.get("set")) == g]
        if len(sub) < 2:
            continue
        label = perception_label(g[0]) + (f" ({g[1]})" if g[1] else "")
        s = [f"{a['controller']} {a['success_rate']:.3f} above " + ", ".join(
             f"{b['controller']} {b['success_rate']:.3f}" for b in bs) for a, bs in _grouped(separated(sub), 0).values()]
        t = [f"{a['controller']} {a['median_time_s']:.2f} s faster than " + ", ".join(
             f"{b['controller']} {b['median_time_s']:.2f} s" for b in bs)
             for a, bs in _grouped(separated(sub, "time_lo", "time_hi"), 1).values()]
        if not s and not t:
            parts.append(f"{label}: the success and time intervals of {len(sub)} controllers all overlap")
        else:
            parts.append(f"{label}: " + "; ".join((["success " + "; ".join(s)] if s else [])
                                                  + (["median harvest time " + "; ".join(t)] if t else [])))
    return ("Intervals that do not overlap (95 %) -- " + ". ".join(parts) + ".") if parts else ""


def costliest_text(rows: list[dict]) -> str:
    """Which perception error costs the most harvests over the rows with estimated perception."""
    tot: dict[str, int] = {}
    fails = 0
    for r in rows:
        if r["perception"] == "oracle":
            continue
        for c, k in (r.get("cause_counts") or {}).items():
            tot[c] = tot.get(c, 0) + k
            fails += k
    perception_causes = next((r["perception_causes"] for r in rows if r.get("perception_causes")), [])
    per = {c: k for c, k in tot.items() if c in perception_causes}
    if not per:
        return ""
    worst = max(per, key=lambda c: (per[c], -perception_causes.index(c)))
    trials = sum(r["n"] for r in rows if r["perception"] != "oracle")
    other = ", ".join(f"{c} {tot[c]}" for c in sorted(tot, key=lambda c: -tot[c]) if c != worst)
    return (f"The perception error that costs the most harvests: {worst} -- {per[worst]} of the {fails} failures "
            f"({per[worst] / fails:.0%}) in {trials} trials with estimated perception (the others: {other}).")


def control_section(control: dict, root: Path) -> Section:
    """``control[controller][perception]``: a ControlResult (perception "model:NAME": that model in the loop)."""
    sec = Section("control", "Control: harvest success in the kinematic simulation")
    rows = []
    for ctrl, per in control.items():
        for perception, res in per.items():
            r = res.metrics
            lab = r.get("conditions", "lab") in (None, "lab")
            tgt = f">= {TARGET[2]}" if (ctrl, perception) == TARGET[:2] and lab else ""
            args = _cli_args(perception, r)
            sec.rows.append(Row(f"{ctrl} / {perception_label(perception)}: success rate", res.success_rate,
                                res.ci95, res.n, paper_text(ctrl, res.paper), tgt,
                                todo=steps.control(ctrl, args, res.n),
                                more=lambda n, c=ctrl, a=args: steps.more_trials(c, a, n), unit="trials"))
            tci = r.get("median_time_ci95") or [None, None]
            cz = r.get("causes") or {}
            rows.append({"controller": ctrl, "perception": perception, "set": r.get("set"),
                         "success_rate": res.success_rate,
                         "ci_low": res.ci95[0], "ci_high": res.ci95[1], "n": r.get("n"),
                         "median_time_s": r.get("median_time_s"), "time_lo": tci[0], "time_hi": tci[1],
                         "mean_time_s": r.get("mean_time_s"), "failures": r.get("failures"),
                         "main_cause": next(iter(cz.get("counts") or {}), ""),
                         "cause_counts": cz.get("counts") or {}, "cause_vocabulary": cz.get("vocabulary") or [],
                         "perception_causes": cz.get("perception") or [], "episodes_per_min": r.get("episodes_per_min")})
    if rows:
        hidden = ("cause_counts", "cause_vocabulary", "perception_causes")
        table = pd.DataFrame([{k: v for k, v in x.items() if k not in hidden} for x in rows])
        table["perception"] = [perception_label(p) for p in table["perception"]]
        sec.tables.append(("per controller", table))
        vocabulary = list(dict.fromkeys(c for x in rows for c in [*x["cause_vocabulary"], *x["cause_counts"]]))
        present = [c for c in vocabulary if any(c in x["cause_counts"] for x in rows)]
        if present:
            fr = [{"controller": x["controller"], "perception": perception_label(x["perception"]),
                   "failures": sum(x["cause_counts"].values()),
                   **{c: round(x["cause_counts"].get(c, 0) / max(sum(x["cause_counts"].values()), 1), 3)
                      for c in present}} for x in rows]
            sec.tables.append(("failure causes (fraction of each row's failures)", pd.DataFrame(fr)))
        first = next(iter(next(iter(control.values())).values())).metrics
        perceptions = ", ".join(dict.fromkeys(perception_label(p) for v in control.values() for p in v))
        cond = first.get("conditions") or "lab"
        sec.about = (f"control: harvest success of {', '.join(control)} ({perceptions} perception), "
                     f"{first.get('n')} simulated trials each ({first.get('mode')} mode"
                     + (f", {cond} conditions)" if cond != "lab" else ")"))
        mod = next((res.metrics for per in control.values() for p, res in per.items() if p.startswith("model:")),
                   None)
        if mod is not None and first.get("model") is None:
            sec.about += f"; {mod.get('model')} in the loop: {mod.get('n')} render-mode trials each"
    note = all_perfect_note(rows)
    if note:
        sec.text, sec.notes = note, [note]
    else:
        cost = costliest_text(rows)
        text = " ".join(t for t in (separation_text(rows), cost) if t)
        if text:
            sec.text = text
            sec.notes = [cost] if cost else []
    sec.images = pngs(root / "control")
    return sec
