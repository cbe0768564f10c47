"""Small helpers of the report sections: a stage's plots, an interval from a metrics dict, gallery frame ids."""
from __future__ import annotations

from pathlib import Path

MAX_IMAGES = 8


def pngs(folder: Path, names: tuple[str, ...] = ()) -> list[Path]:
    """Up to MAX_IMAGES PNGs under ``folder`` (those whose name contains one of ``names``), sorted."""
    if not folder.is_dir():
        return []
    found = sorted(folder.rglob("*.png"))
    if names:
        found = [p for p in found if any(n in p.stem for n in names)]
    return found[:MAX_IMAGES]


def ci_of(d: dict | None, key: str):
    """``d[key]`` as an interval (lo, hi), or None when it is not a pair of numbers."""
    v = (d or {}).get(key)
    ok = isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)
    return tuple(v) if ok else None


def gallery_frames(images: list[Path], gallery: dict) -> dict[Path, list]:
    """Per gallery PNG (``gallery_<key>.png``, the key's '/' as '_', as evaluation.plots names them) the image
    ids of its tiles, in drawing order."""
    by_stem = {f"gallery_{k.replace('/', '_')}": items for k, items in (gallery or {}).items()}
    return {p: [it.get("image_id") for it in by_stem[p.stem]] for p in images if p.stem in by_stem}
