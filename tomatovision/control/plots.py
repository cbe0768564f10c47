"""Plots of an episode's history (error trajectories like Fig. 11 of the hybrid-visual-servo paper, the camera
path in 3-D, joint values like Fig. 8 of the soft-gripper paper, twists) and of success-rate sweeps."""
from __future__ import annotations

from pathlib import Path

import numpy as np

ERROR_LABELS = ("e1 (px)", "e2 (px)", "e3 (m)", "e4 (deg)", "e5 (deg)")


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _phase_lines(ax, h) -> None:
    mode = h["mode"]
    if len(mode) == 0:
        return
    for i in np.flatnonzero(mode[1:] != mode[:-1]) + 1:
        ax.axvline(h["t"][i], color="0.5", ls="--", lw=0.8)
        ax.text(h["t"][i], ax.get_ylim()[1], f" {mode[i]}", fontsize=7, va="top", color="0.3")


def _finish(fig, path):
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, bbox_inches="tight")
        _plt().close(fig)
        return path
    return fig


def plot_errors(ep, path=None, title=None):
    """e1..e5 against time (measured; true errors dashed when recorded), phase switches as dashed lines."""
    plt = _plt()
    h = ep.arrays()
    labels = getattr(ep, "error_labels", ERROR_LABELS)
    if len(labels) > 5:  # many point features: one panel
        fig, ax = plt.subplots(figsize=(7, 4))
        if len(h["t"]):
            for i, lab in enumerate(labels):
                ax.plot(h["t"], h["errors"][:, i], lw=1.0, label=lab)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("feature error (px)")
        ax.legend(fontsize=6, ncol=4)
        ax.set_title(title or f"{ep.name}: feature errors")
        return _finish(fig, path)
    fig, axes = plt.subplots(5, 1, figsize=(7, 8), sharex=True)
    for i, ax in enumerate(axes):
        if len(h["t"]):
            ax.plot(h["t"], h["errors"][:, i], lw=1.2, label="measured")
            if np.isfinite(h["errors_true"][:, i]).any():
                ax.plot(h["t"], h["errors_true"][:, i], lw=0.9, ls="--", label="true")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel(ERROR_LABELS[i])
        _phase_lines(ax, h)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title or f"{ep.name}: error trajectories")
    return _finish(fig, path)


def plot_camera_path(ep, path=None, title=None):
    """The camera's path in the base frame (3-D), start and end marked, and the target centre."""
    plt = _plt()
    h = ep.arrays()
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    p = h["cam_pos"]
    if len(p):
        ax.plot(p[:, 0], p[:, 1], p[:, 2], lw=1.5)
        ax.scatter(*p[0], color="g", label="start")
        ax.scatter(*p[-1], color="b", label="end")
    if getattr(ep, "camera", None) is not None:
        c, _ = ep.camera.world.target_base()
        ax.scatter(*c, color="r", marker="*", s=80, label="fruit")
    elif hasattr(ep, "P"):
        ax.scatter(ep.P[:, 0], ep.P[:, 1], ep.P[:, 2], color="r", marker="*", s=40, label="points")
    pts = [p] if len(p) else []
    if getattr(ep, "camera", None) is not None:
        pts.append(np.asarray(c, float)[None])
    elif hasattr(ep, "P"):
        pts.append(ep.P)
    if pts:  # equal scales on the three axes
        allp = np.vstack(pts)
        mid, half = 0.5 * (allp.min(0) + allp.max(0)), max(float(np.ptp(allp, 0).max()) / 2, 0.02)
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    ax.set_title(title or f"{ep.name}: camera path")
    return _finish(fig, path)


def plot_joints(ep, path=None, title=None):
    """Joint values against time with the phase boundaries (cf. the soft-gripper paper's Fig. 8)."""
    plt = _plt()
    h = ep.arrays()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    if len(h["t"]):
        for j in range(h["q"].shape[1]):
            ax.plot(h["t"], np.degrees(h["q"][:, j]), lw=1.2, label=f"q{j + 1}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint (deg)")
    _phase_lines(ax, h)
    ax.legend(fontsize=7, ncol=6, loc="lower right")
    ax.set_title(title or f"{ep.name}: joints")
    return _finish(fig, path)


def plot_twist(ep, path=None, title=None):
    """Commanded camera twist against time."""
    plt = _plt()
    h = ep.arrays()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    if len(h["t"]):
        for j, n in enumerate(("vx", "vy", "vz")):
            a1.plot(h["t"], h["twist"][:, j], label=n)
        for j, n in enumerate(("wx", "wy", "wz")):
            a2.plot(h["t"], h["twist"][:, 3 + j], label=n)
    a1.set_ylabel("m/s")
    a2.set_ylabel("rad/s")
    a2.set_xlabel("time (s)")
    a1.legend(fontsize=7, ncol=3)
    a2.legend(fontsize=7, ncol=3)
    fig.suptitle(title or f"{ep.name}: commanded camera twist")
    return _finish(fig, path)


def plot_sweep(rows: list[dict], x_key: str, path, title: str, xlabel: str):
    """Success rate with its 95 % Wilson interval against a swept parameter."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    x = np.array([r[x_key] for r in rows], float)
    y = np.array([r["success_rate"] for r in rows], float)
    lo = np.array([r["ci95"][0] for r in rows], float)
    hi = np.array([r["ci95"][1] for r in rows], float)
    ax.errorbar(x, y, yerr=[y - lo, hi - y], marker="o", capsize=3)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success rate")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    return _finish(fig, path)


def plot_success_by_variant(metrics: dict, path, title: str | None = None):
    """Success rate per scenario variant with its 95 % Wilson interval (n under each bar)."""
    plt = _plt()
    by = metrics.get("by_variant") or {"all": metrics}
    names = list(by)
    y = np.array([by[v]["success_rate"] for v in names], float)
    lo = np.array([by[v]["ci95"][0] for v in names], float)
    hi = np.array([by[v]["ci95"][1] for v in names], float)
    fig, ax = plt.subplots(figsize=(max(3.5, 1.1 * len(names) + 2), 3.5))
    ax.bar(range(len(names)), y, yerr=[y - lo, hi - y], capsize=4, color="#6a9f58")
    ax.set_xticks(range(len(names)), [f"{v}\nn={by[v]['n']}" for v in names])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title(title or f"{metrics.get('controller', '')}: success by variant")
    ax.grid(alpha=0.3, axis="y")
    return _finish(fig, path)
