"""Dataset statistics (``tomatovision dataset info``): counts from the annotations, no image is decoded."""
from __future__ import annotations

import math
from collections import Counter

import numpy as np

from ..instances import CLASSES
from ..labels import APPROACH_LABELS, CATEGORIES, FruitLabel

DISTANCE_BIN_M = 0.10


def dataset_info(ds) -> dict:
    """Counts by class, split, peduncle category (I/II/III), approach label, fruit type and ripeness;
    a 10 cm histogram of fruit distance; quartiles of the visible fraction (None when no 3D label)."""
    by_class = Counter()
    by_split_images = Counter()
    by_split_class: dict[str, Counter] = {}
    linked = Counter()
    labels: list[FruitLabel] = []
    ripeness, attrs = Counter(), {}
    for rec in ds.images:
        split = str(rec.get("split"))
        by_split_images[split] += 1
        sc = by_split_class.setdefault(split, Counter())
        for a in ds.anns.get(rec["id"], []):
            cls = ds.cat_names[a["category_id"]]
            by_class[cls] += 1
            sc[cls] += 1
            if a.get("fruit_id") is not None and cls != "fruit":
                linked[cls] += 1
            if cls != "fruit":
                continue
            lab = FruitLabel.from_dict(a["fruit_3d"]) if "fruit_3d" in a else None
            if lab is not None:
                labels.append(lab)
            a_attrs = a.get("attributes") or {}
            for k, v in a_attrs.items():
                attrs.setdefault(k, Counter())[str(v)] += 1
            ripeness[str(a_attrs.get("ripeness") or (lab.ripeness if lab else "unknown"))] += 1
    n_fruit = by_class["fruit"]
    return {
        "images": len(ds.images),
        "has_depth": bool(ds.has_depth),
        "skipped": len(ds.skipped),
        "images_by_split": dict(sorted(by_split_images.items())),
        "instances_by_class": {c: by_class[c] for c in CLASSES if by_class[c]},
        "instances_by_split": {s: {c: n[c] for c in CLASSES if n[c]} for s, n in sorted(by_split_class.items())},
        "linked_to_fruit": dict(linked),
        "fruits": n_fruit,
        "fruits_with_3d": len(labels),
        "by_category": {c: sum(lab.category == c for lab in labels) for c in CATEGORIES} if labels else {},
        "by_approach": {c: sum(lab.approach == c for lab in labels) for c in APPROACH_LABELS} if labels else {},
        "fruit_types": dict(Counter(lab.fruit_type for lab in labels)),
        "ripeness": dict(ripeness),
        "fruit_attributes": {k: dict(v) for k, v in attrs.items()},
        "distance_histogram": distance_histogram([lab.distance_m for lab in labels]),
        "visible_fraction": quartiles([lab.visible_fraction for lab in labels]),
    }


def distance_histogram(d_m: list[float], bin_m: float = DISTANCE_BIN_M) -> list[dict]:
    """Counts per [lo, hi) bin of ``bin_m`` metres, from the bin of the nearest to that of the farthest value."""
    d = np.asarray([x for x in d_m if math.isfinite(x)], float)
    if d.size == 0:
        return []
    k = np.floor(d / bin_m + 1e-9).astype(int)
    counts = np.bincount(k - k.min())
    return [{"lo_m": round((k.min() + i) * bin_m, 6), "hi_m": round((k.min() + i + 1) * bin_m, 6), "count": int(c)}
            for i, c in enumerate(counts)]


def quartiles(x: list[float]) -> dict | None:
    """min, q1, median, q3, max (linear interpolation) and n; None for no values."""
    v = np.asarray([a for a in x if math.isfinite(a)], float)
    if v.size == 0:
        return None
    q = np.percentile(v, [0, 25, 50, 75, 100])
    return {"n": int(v.size), **{k: float(x) for k, x in zip(("min", "q1", "median", "q3", "max"), q)}}


def format_info(info: dict) -> str:
    """A readable multi-line table of ``dataset_info``."""
    out = [f"images: {info['images']}   depth: {'yes' if info['has_depth'] else 'no (RGB only)'}"
           f"   skipped: {info['skipped']}"]
    classes = list(info["instances_by_class"])
    splits = list(info["instances_by_split"])
    head = f"{'split':<10}{'images':>8}" + "".join(f"{c:>11}" for c in classes)
    out += ["", "instances by split", head, "-" * len(head)]
    for s in splits:
        row = info["instances_by_split"][s]
        out.append(f"{s:<10}{info['images_by_split'][s]:>8}" + "".join(f"{row.get(c, 0):>11}" for c in classes))
    out.append(f"{'total':<10}{info['images']:>8}" + "".join(f"{info['instances_by_class'][c]:>11}" for c in classes))
    if info["linked_to_fruit"]:
        out.append("linked to a fruit: " + ", ".join(f"{c} {n}" for c, n in info["linked_to_fruit"].items()))
    out += ["", f"fruits: {info['fruits']}   with 3D labels: {info['fruits_with_3d']}"]
    for key, title in (("by_category", "peduncle category"), ("by_approach", "approach"),
                       ("fruit_types", "fruit type"), ("ripeness", "ripeness")):
        if info[key]:
            out.append(f"  {title:<18}" + "  ".join(f"{k}: {v}" for k, v in info[key].items()))
    for k, v in info["fruit_attributes"].items():
        if k != "ripeness":
            out.append(f"  {'attr ' + k:<18}" + "  ".join(f"{a}: {n}" for a, n in v.items()))
    if info["distance_histogram"]:
        out += ["", "fruit distance (m)"]
        peak = max(b["count"] for b in info["distance_histogram"])
        for b in info["distance_histogram"]:
            bar = "#" * max(1, round(30 * b["count"] / peak)) if b["count"] else ""
            out.append(f"  {b['lo_m']:.1f}-{b['hi_m']:.1f} {b['count']:>6} {bar}")
    vf = info["visible_fraction"]
    if vf:
        out += ["", f"visible fraction (n={vf['n']}): min {vf['min']:.2f}  q1 {vf['q1']:.2f}  "
                    f"median {vf['median']:.2f}  q3 {vf['q3']:.2f}  max {vf['max']:.2f}"]
    return "\n".join(out)
