"""PNG figures of evaluation results (matplotlib, Agg backend): confusion matrices, error vs distance,
error histograms and galleries of the worst fruits with the estimator's geometry drawn on the crop."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..geometry import sphere_circle  # noqa: E402
from ..labels import CATEGORIES  # noqa: E402
from .report_table import MIN_N, n_label  # noqa: E402

TILE_PX = 160
ELLIPSE_COLOURS = ((255, 255, 0), (0, 255, 0), (255, 0, 255))  # E_base, E_in, E_out
DPI = 100


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _bins(by_distance: dict) -> tuple[np.ndarray, list[dict]]:
    items = list(by_distance.values())
    return np.array([0.5 * (b["lo_m"] + b["hi_m"]) for b in items]), items


# ---------------------------------------------------------------------------------------------- approach

def approach_plots(res, out: Path) -> list[Path]:
    m = res.metrics
    paths = [_confusion(m, out / "confusion.png"), _accuracy(m, out / "accuracy_by_category.png"),
             _accuracy_vs_distance(m, out / "accuracy_vs_distance.png")]
    for name, items in res.gallery.items():
        paths.append(gallery(items, _approach_tile, f"approach {name}: misclassified fruits (label -> prediction)",
                             out / f"gallery_{name}.png"))
    return paths


def _confusion(m: dict, path: Path) -> Path:
    names = list(m["methods"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.8), squeeze=False)
    for ax, name in zip(axes[0], names):
        c = m["methods"][name]["confusion"]
        mat = np.asarray(c["matrix"], float)
        ax.imshow(mat, cmap="Blues")
        for i in range(mat.shape[0]):
            for j in range(mat.shape[1]):
                ax.text(j, i, int(mat[i, j]), ha="center", va="center",
                        color="white" if mat[i, j] > 0.6 * max(mat.max(), 1) else "black")
        ax.set_xticks(range(len(c["cols_pred"])), c["cols_pred"])
        ax.set_yticks(range(len(c["rows_truth"])), c["rows_truth"])
        ax.set_xlabel("predicted")
        ax.set_ylabel("label")
        ax.set_title(f"{name} (overall {m['methods'][name]['accuracy']['overall'] or 0:.3f})")
    fig.suptitle("approach confusion matrices")
    return _save(fig, path)


def _accuracy(m: dict, path: Path) -> Path:
    keys = list(CATEGORIES) + ["mean"]
    names = list(m["methods"])
    width = 0.8 / (len(names) + 1)
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    x = np.arange(len(keys))
    for k, name in enumerate(names + ["paper"]):
        if name == "paper":
            vals = [m["paper"]["accuracy"].get(c) for c in keys]
            err = None
        else:
            mm = m["methods"][name]
            vals = [mm["accuracy"].get(c) for c in keys]
            cis = [mm["ci95"].get(c) for c in keys]
            err = np.array([[v - ci[0], ci[1] - v] if (v is not None and ci) else [0, 0]
                            for v, ci in zip(vals, cis)]).T
        v = np.array([np.nan if a is None else a for a in vals], float)
        bars = ax.bar(x + (k - len(names) / 2) * width, np.nan_to_num(v), width, yerr=err, capsize=3,
                      label="paper Table 2" if name == "paper" else name)
        if name != "paper":  # too few fruits: hatched and faint, the interval says how little it means
            for b, c in zip(bars, keys):
                if (mm["n"].get(c) or 0) < MIN_N:
                    b.set_alpha(0.35)
                    b.set_hatch("//")
    n0 = m["methods"][names[0]]["n"]
    ax.set_xticks(x, [f"{c}\n{n_label(n0.get(c))}" for c in keys], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("accuracy")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"approach accuracy by peduncle category (95 % Wilson CI; hatched: n < {MIN_N})")
    return _save(fig, path)


def _accuracy_vs_distance(m: dict, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for name, mm in m["methods"].items():
        xs, items = _bins(mm["by_distance"])
        if not len(xs):
            continue
        ys = np.array([b["accuracy"] for b in items], float)
        lo = np.array([b["ci95"][0] if b["ci95"] else b["accuracy"] for b in items], float)
        hi = np.array([b["ci95"][1] if b["ci95"] else b["accuracy"] for b in items], float)
        line = ax.errorbar(xs, ys, yerr=[ys - lo, hi - ys], marker="o", capsize=3, label=name)
        few = np.array([(b.get("n") or 0) < MIN_N for b in items])
        if few.any():  # open markers: fewer than MIN_N fruits in the bin
            ax.plot(xs[few], ys[few], "o", mfc="white", mec=line[0].get_color(), zorder=3)
    ax.plot([], [], "o", mfc="white", mec="k", label=f"n < {MIN_N} (too few)")
    ax.set_xlabel("fruit distance (m)")
    ax.set_ylabel("accuracy")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8)
    ax.set_title("approach accuracy vs distance (10 cm bins)")
    return _save(fig, path)


def _approach_tile(it: dict) -> tuple[np.ndarray | None, str]:
    title = f"{it['image_id']}/{it['fruit_id']} {it['category']}\n{it['label']} -> {it['pred']} ({it['rule']})"
    if it.get("rgb") is None:
        return None, title
    img, s = _upscale(it["rgb"])
    img = _overlay(img, _resize_mask(it["peduncle"], img.shape), (60, 220, 75))
    _contour(img, _resize_mask(it["mask"], img.shape), (230, 25, 75))
    for e, col in zip(it.get("ellipses", []), ELLIPSE_COLOURS):
        (cx, cy), (w, h), ang = e
        cv2.ellipse(img, ((cx * s + 0.5 * (s - 1), cy * s + 0.5 * (s - 1)), (w * s, h * s), ang), col, 1, cv2.LINE_AA)
    return img, title


# ---------------------------------------------------------------------------------------------- pose

def pose_plots(res, out: Path) -> list[Path]:
    df, m = res.per_fruit, res.metrics
    paths = [_pose_hist(df, m, out / "error_histograms.png"), _pose_vs_distance(df, m, out / "error_vs_distance.png")]
    for mode, items in res.gallery.items():
        paths.append(gallery(items, _pose_tile, f"pose ({mode}): worst fruits; P1 red, P2 blue, centroid white, "
                             "label axis green, predicted yellow", out / f"gallery_{mode}.png"))
    return paths


def _pose_hist(df, m, path: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, q in zip(axes, ("phi", "theta")):
        cols = [(mode, f"{mode}.{q}_err_deg") for mode in m["modes"] if f"{mode}.{q}_err_deg" in df]
        top = max([float(df[c].max()) for _, c in cols if df[c].notna().any()] + [1.0])
        bins = np.linspace(0, top, 31)
        for mode, c in cols:
            vals = df[c].dropna().to_numpy(float)
            if q == "phi" and mode != m["primary"] and mode != "spheroid":
                continue  # phi is the same eq. (1) value for every paper mode
            ax.hist(vals, bins=bins, histtype="step", linewidth=1.5, label=f"{mode} (MAE {np.mean(vals):.2f})")
        ax.set_xlabel(f"|{q} error| (deg)")
        ax.set_ylabel("fruits")
        ax.legend(fontsize=8)
    fig.suptitle("pose error histograms")
    return _save(fig, path)


def _pose_vs_distance(df, m, path: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, q in zip(axes, ("phi", "theta")):
        for mode, mm in m["modes"].items():
            if q == "phi" and mode != m["primary"] and mode != "spheroid":
                continue
            c = f"{mode}.{q}_err_deg"
            if c not in df:
                continue
            ok = df[c].notna()
            ax.scatter(df.loc[ok, "distance_m"], df.loc[ok, c], s=6, alpha=0.35)
            xs, items = _bins(mm["by_distance"])
            if len(xs):
                ax.plot(xs, [b[f"{q}_mae_deg"] for b in items], marker="o", label=f"{mode} MAE per bin")
        ax.set_xlabel("fruit distance (m)")
        ax.set_ylabel(f"|{q} error| (deg)")
        ax.legend(fontsize=8)
    fig.suptitle("pose error vs distance")
    return _save(fig, path)


def _pose_tile(it: dict) -> tuple[np.ndarray | None, str]:
    title = (f"{it['image_id']}/{it['fruit_id']} {it['shape']}\nphi {it['phi_label']:.0f}->{it['phi_pred']:.0f} "
             f"th {it['theta_label']:.0f}->{it['theta_pred']:.0f}")
    img, s = _upscale(it["rgb"])
    _contour(img, _resize_mask(it["mask"], img.shape), (230, 25, 75))

    def pt(p):
        return (int(round(p[0] * s + 0.5 * (s - 1))), int(round(p[1] * s + 0.5 * (s - 1))))

    if it.get("centroid") is not None:
        c = pt(it["centroid"])
        half = 0.45 * min(img.shape[:2])
        for phi, col in ((it["phi_label"], (0, 255, 0)), (it["phi_pred"], (255, 255, 0))):
            d = np.array([math.sin(math.radians(phi)), math.cos(math.radians(phi))]) * half
            cv2.line(img, (int(c[0] - d[0]), int(c[1] - d[1])), (int(c[0] + d[0]), int(c[1] + d[1])), col, 1,
                     cv2.LINE_AA)
        cv2.circle(img, c, 3, (255, 255, 255), -1, cv2.LINE_AA)
    for key, col in (("p1", (255, 0, 0)), ("p2", (0, 128, 255))):
        if it.get(key) is not None:
            cv2.circle(img, pt(it[key]), 4, col, -1, cv2.LINE_AA)
    return img, title


# ---------------------------------------------------------------------------------------------- position

def position_plots(res, out: Path) -> list[Path]:
    df, m = res.per_fruit, res.metrics
    paths = [_position_vs_distance(m, out / "error_vs_distance.png"),
             _position_hist(df, m, out / "error_histograms.png")]
    best = m["headline"].get("best")
    paper_combo = f"{m['paper']['method']}/{m['paper']['region']}" if m.get("paper") else None
    for k in dict.fromkeys([best, paper_combo]):
        if k in res.gallery:
            paths.append(gallery(res.gallery[k], _position_tile, f"position {k}: worst fruits; fitted sphere yellow, "
                                 "label green", out / f"gallery_{k.replace('/', '_')}.png"))
    return paths


def _position_vs_distance(m: dict, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    floor_done = False
    for k, mm in m["methods"].items():
        xs, items = _bins(mm["by_distance"])
        ok = [i for i, b in enumerate(items) if b["median_mm"] is not None]
        if not ok:
            continue
        line, = ax.plot(xs[ok], [items[i]["median_mm"] for i in ok], marker="o", ms=3, label=k)
        few = [i for i in ok if (items[i].get("n") or 0) < MIN_N]
        if few:  # open markers: too few fruits in the bin
            ax.plot(xs[few], [items[i]["median_mm"] for i in few], "o", ms=5, mfc="white", mec=line.get_color())
        if not floor_done:
            fl = [i for i in ok if items[i]["noise_floor_median_mm"] is not None]
            if fl:
                ax.plot(xs[fl], [items[i]["noise_floor_median_mm"] for i in fl], "k--", lw=2, label="noise floor")
                floor_done = True
    lo, hi = m["headline"]["range_m"]
    ax.axvspan(lo, hi, color="0.9", zorder=0)
    ax.set_yscale("log")
    ax.set_xlabel("fruit distance (m)")
    ax.set_ylabel("median centre error (mm)")
    _legend_or_note(ax, ncol=2)
    ax.set_title(f"position error vs distance (10 cm bins; headline range {lo:g}-{hi:g} m shaded; "
                 f"open: n < {MIN_N})", fontsize=9)
    return _save(fig, path)


def _legend_or_note(ax, ncol: int = 1) -> None:
    """The legend, or a note when no method answered a fruit (nothing was drawn)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, ncol=ncol)
    else:
        ax.text(0.5, 0.5, "no method answered a fruit (no predicted fruit matched?)", ha="center",
                transform=ax.transAxes)


def _position_hist(df, m: dict, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    cols = [k for k in m["methods"] if f"{k}.err_mm" in df]
    vals = {k: df[f"{k}.err_mm"].dropna().to_numpy(float) for k in cols}
    allv = np.concatenate([v for v in vals.values() if len(v)] or [np.ones(1)])
    bins = np.logspace(np.log10(max(allv.min(), 1e-2)), np.log10(max(allv.max(), 1e-1)), 40)
    for k, v in vals.items():
        if len(v):
            ax.hist(v, bins=bins, histtype="step", linewidth=1.3, label=f"{k} (median {np.median(v):.1f})")
    ax.set_xscale("log")
    ax.set_xlabel("centre error (mm)")
    ax.set_ylabel("fruits")
    _legend_or_note(ax)
    ax.set_title("position error histograms (all scored distances)")
    return _save(fig, path)


def _position_tile(it: dict) -> tuple[np.ndarray | None, str]:
    if "err_mm" in it:
        c = np.asarray(it["label_center"], float)
        los = 1000.0 * float(np.subtract(it["center"], c) @ c) / float(np.linalg.norm(c))
        err = f"{it['err_mm']:.1f} mm (los {los:+.1f})"
    else:
        err = f"failed: {it['reason'][:28]}"
    title = f"{it['image_id']}/{it['fruit_id']}\n{err}"
    if it.get("rgb") is None:
        return None, title
    img, s = _upscale(it["rgb"])
    _contour(img, _resize_mask(it["mask"], img.shape), (230, 25, 75))
    for key_c, key_r, col in (("label_center", "label_radius", (0, 255, 0)), ("center", "radius", (255, 255, 0))):
        if it.get(key_c) is None:
            continue
        circ = sphere_circle(it[key_c], it[key_r], it["intrinsics"])
        if circ is not None:
            (u, v), r = circ
            cv2.circle(img, (int(round(u * s + 0.5 * (s - 1))), int(round(v * s + 0.5 * (s - 1)))),
                       max(1, int(round(r * s))), col, 1, cv2.LINE_AA)
            cv2.circle(img, (int(round(u * s + 0.5 * (s - 1))), int(round(v * s + 0.5 * (s - 1)))), 2, col, -1)
    return img, title


# ---------------------------------------------------------------------------------------------- gallery

def _upscale(rgb: np.ndarray) -> tuple[np.ndarray, int]:
    """Nearest-neighbour upscaling by an integer factor to about TILE_PX on the long side."""
    s = max(1, int(TILE_PX // max(rgb.shape[:2])))
    img = np.ascontiguousarray(np.repeat(np.repeat(rgb, s, axis=0), s, axis=1))
    return img, s


def _resize_mask(mask: np.ndarray, shape) -> np.ndarray:
    s = shape[0] // mask.shape[0]
    return np.repeat(np.repeat(mask, s, axis=0), s, axis=1)


def _overlay(img: np.ndarray, mask: np.ndarray, colour) -> np.ndarray:
    out = img.astype(np.float32)
    out[mask] = 0.5 * out[mask] + 0.5 * np.asarray(colour, np.float32)
    return np.ascontiguousarray(out.astype(np.uint8))


def _contour(img: np.ndarray, mask: np.ndarray, colour) -> None:
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, cs, -1, colour, 1, cv2.LINE_AA)


def gallery(items: list[dict], tile, title: str, path: Path, cols: int = 6) -> Path:
    """A grid of drawn crops (``tile(item) -> (image or None, caption)``); an empty list writes a note."""
    n = max(1, len(items))
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.5 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    if not items:
        axes[0, 0].text(0, 0.5, "no such fruit", fontsize=12)
    for ax, it in zip(axes.ravel(), items):
        img, caption = tile(it)
        if img is not None:
            ax.imshow(img)
        else:
            ax.text(0.5, 0.5, "no mask", ha="center", va="center")
        ax.set_title(caption, fontsize=7)
    fig.suptitle(title, fontsize=9, y=1.0 + 0.06 / rows)
    return _save(fig, path)
