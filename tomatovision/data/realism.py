"""Realism check: colour, exposure, texture, noise and compression statistics of a dataset's images, and the
fruits' count and size, compared with a reference set (real photos, when a user has them) or with what the
hidden real photos are described to look like (``PHOTO_TARGETS``). ``tomatovision dataset realism``.

Images are measured at a long side of 1024 px (``LONG_SIDE``) so that sets of different resolutions compare.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LONG_SIDE = 1024
# the real greenhouse photos as issue 13 describes them (fruit sizes at a long side of 1024 px)
PHOTO_TARGETS = {
    "fruits_per_image": (12.0, 26.0, "about 19 fruits per image"),
    "fruit_px_p10": (10.0, 35.0, "fruits from about 20 px"),
    "fruit_px_p90": (120.0, 300.0, "... to about 250 px"),
    "jpeg_blockiness": (1.03, 3.0, "JPEG compression"),
}
STATS = ("L_mean", "L_std", "a_mean", "b_mean", "saturation", "colourfulness", "clipped", "dark",
         "laplacian_var", "spectrum_slope", "noise_sigma", "jpeg_blockiness")


def _resize(rgb: np.ndarray) -> np.ndarray:
    import cv2

    s = LONG_SIDE / max(rgb.shape[:2])
    if abs(s - 1) < 1e-6:
        return rgb
    return cv2.resize(rgb, (round(rgb.shape[1] * s), round(rgb.shape[0] * s)), interpolation=cv2.INTER_AREA)


def spectrum_slope(grey: np.ndarray) -> float:
    """Slope of the radially averaged log power spectrum against log frequency (natural photos: about -2)."""
    g = grey.astype(np.float32) - grey.mean()
    h, w = g.shape
    win = np.outer(np.hanning(h), np.hanning(w)).astype(np.float32)
    p = np.abs(np.fft.fftshift(np.fft.fft2(g * win))) ** 2
    yy, xx = np.indices(p.shape)
    r = np.hypot(yy - h / 2, xx - w / 2).astype(int)
    radial = np.bincount(r.ravel(), p.ravel()) / np.maximum(np.bincount(r.ravel()), 1)
    f = np.arange(len(radial))
    sel = (f >= 4) & (f <= min(h, w) // 2 - 1) & (radial > 0)
    return float(np.polyfit(np.log(f[sel]), np.log(radial[sel]), 1)[0])


def noise_sigma(grey: np.ndarray) -> float:
    """Immerkaer's fast noise estimate (grey levels): a Laplacian-difference mask, averaged over the image."""
    import cv2

    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    r = cv2.filter2D(grey.astype(np.float32), -1, k)[1:-1, 1:-1]
    h, w = r.shape
    return float(np.sqrt(np.pi / 2) * np.abs(r).sum() / (6 * h * w))


def jpeg_blockiness(grey: np.ndarray) -> float:
    """Mean absolute horizontal + vertical step across 8-px block boundaries over the mean step elsewhere
    (1 without block coding, above 1 with JPEG's 8 x 8 blocks). Measured at the image's own resolution."""
    g = grey.astype(np.float32)
    dx, dy = np.abs(np.diff(g, axis=1)), np.abs(np.diff(g, axis=0))
    bx = (np.arange(dx.shape[1]) % 8) == 7
    by = (np.arange(dy.shape[0]) % 8) == 7
    on = dx[:, bx].mean() + dy[by].mean()
    off = dx[:, ~bx].mean() + dy[~by].mean()
    return float(on / max(off, 1e-6))


def image_stats(rgb: np.ndarray) -> dict[str, float]:
    """The ``STATS`` of one uint8 RGB image (module doc)."""
    import cv2

    own_grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    img = _resize(rgb)
    lab = cv2.cvtColor(img, cv2.COLOR_RGB2LAB).astype(np.float32)
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32)
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    r, g, b = (img[..., i].astype(np.float32) for i in range(3))
    rg, yb = r - g, 0.5 * (r + g) - b
    colourful = np.hypot(rg.std(), yb.std()) + 0.3 * np.hypot(rg.mean(), yb.mean())  # Hasler & Suesstrunk 2003
    return {"L_mean": float(lab[..., 0].mean() * 100 / 255), "L_std": float(lab[..., 0].std() * 100 / 255),
            "a_mean": float(lab[..., 1].mean() - 128), "b_mean": float(lab[..., 2].mean() - 128),
            "saturation": float(hsv[..., 1].mean() / 255), "colourfulness": float(colourful),
            "clipped": float((img.max(-1) >= 250).mean()), "dark": float((img.max(-1) <= 10).mean()),
            "laplacian_var": float(cv2.Laplacian(grey, cv2.CV_32F).var()), "spectrum_slope": spectrum_slope(grey),
            "noise_sigma": noise_sigma(grey), "jpeg_blockiness": jpeg_blockiness(own_grey)}


@dataclass
class RealismReport:
    """Per-statistic mean and std over a set's images, fruit statistics, and (with a reference) the
    standardised difference of each statistic; ``targets`` checks ``PHOTO_TARGETS``."""

    name: str
    n_images: int
    stats: dict[str, tuple[float, float]]
    fruits: dict[str, float] = field(default_factory=dict)
    reference: "RealismReport | None" = None

    def gaps(self) -> dict[str, float]:
        """|mean difference| / pooled std per statistic, against the reference."""
        if self.reference is None:
            return {}
        out = {}
        for k, (m, s) in self.stats.items():
            m2, s2 = self.reference.stats[k]
            out[k] = abs(m - m2) / max(np.sqrt(0.5 * (s * s + s2 * s2)), 1e-9)
        return out

    def targets(self) -> dict[str, dict]:
        vals = {**self.fruits, "jpeg_blockiness": self.stats["jpeg_blockiness"][0]}
        return {k: {"value": vals.get(k), "range": [lo, hi], "what": what,
                    "ok": vals.get(k) is not None and lo <= vals[k] <= hi}
                for k, (lo, hi, what) in PHOTO_TARGETS.items()}

    def to_dict(self) -> dict:
        return {"name": self.name, "n_images": self.n_images, "long_side": LONG_SIDE,
                "stats": {k: {"mean": m, "std": s} for k, (m, s) in self.stats.items()}, "fruits": self.fruits,
                "photo_targets": self.targets(),
                **({"reference": self.reference.to_dict(), "gaps": self.gaps()} if self.reference else {})}

    def __str__(self) -> str:
        lines = [f"{self.name}: {self.n_images} images (measured at a long side of {LONG_SIDE} px)"]
        gaps = self.gaps()
        for k, (m, s) in self.stats.items():
            ref = ""
            if self.reference is not None:
                m2, s2 = self.reference.stats[k]
                ref = f"   reference {m2:10.4g} ± {s2:<9.3g} gap {gaps[k]:.2f} sd"
            lines.append(f"  {k:15s} {m:10.4g} ± {s:<9.3g}{ref}")
        for k, v in self.fruits.items():
            lines.append(f"  {k:15s} {v:10.4g}")
        lines.append("against the described real photos:")
        for k, t in self.targets().items():
            v = "n/a" if t["value"] is None else f"{t['value']:.3g}"
            lines.append(f"  {k:17s} {v:>8s} in [{t['range'][0]:g}, {t['range'][1]:g}] ({t['what']}): "
                         f"{'ok' if t['ok'] else 'NO'}")
        return "\n".join(lines)


def measure(dataset, split: str | None = None, max_images: int | None = None, name: str | None = None) -> RealismReport:
    """Realism statistics of a loaded dataset (tomatovision.data.load) or its split, at most ``max_images``
    images spread evenly over it."""
    ds = dataset.split(split) if split else dataset
    n = len(ds)
    pick = range(n) if not max_images or max_images >= n else np.linspace(0, n - 1, max_images).round().astype(int)
    rows, counts, sizes = [], [], []
    for k in pick:
        s = ds[int(k)]
        rows.append(image_stats(s.frame.rgb))
        scale = LONG_SIDE / max(s.frame.rgb.shape[:2])
        f = [i for i in s.instances if i.class_name == "fruit"]
        counts.append(len(f))
        sizes += [scale * max(i.bbox[2], i.bbox[3]) for i in f]
    if not rows:
        raise ValueError("no image to measure")
    stats = {k: (float(np.mean([r[k] for r in rows])), float(np.std([r[k] for r in rows]))) for k in STATS}
    fruits = {}
    if sizes:
        fruits = {"fruits_per_image": float(np.mean(counts)), "fruit_px_p10": float(np.percentile(sizes, 10)),
                  "fruit_px_median": float(np.median(sizes)), "fruit_px_p90": float(np.percentile(sizes, 90))}
    return RealismReport(name or str(getattr(dataset, "root", "dataset")), len(rows), stats, fruits)
