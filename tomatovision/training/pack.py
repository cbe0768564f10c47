"""Training packs: a split's stem-seg / unet-seg inputs and targets in one small file that travels to an
accelerator (``tomatovision train pack``; the device machine takes at most 64 MiB with the repository).

A pack is a zip of ``meta.json`` and, per frame, ``NNNNNN.rgb.jpg`` (JPEG, quality ``QUALITY``),
``NNNNNN.depth.png`` (8-bit: depth / 1.5 m, the network's own input scale, steps of 5.9 mm) and
``NNNNNN.label.png`` (the targets of :func:`tomatovision.training.targets.dataset_frames`). ``load_pack`` gives
back what ``load_frames`` gives, so ``train stem-seg --data FILE.tvpack`` trains on it unchanged.
"""
from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from . import PACK_SUFFIX as SUFFIX
QUALITY = 92
FORMAT = "tomatovision-train-pack-1"


def _encode(img: np.ndarray, ext: str, params=()) -> bytes:
    import cv2

    ok, buf = cv2.imencode(ext, img, list(params))
    if not ok:
        raise ValueError(f"cannot encode an image as {ext}")
    return buf.tobytes()


def _frame_files(k: int, x: np.ndarray, y: np.ndarray) -> dict[str, bytes]:
    import cv2

    rgb = np.clip(np.moveaxis(x[:3].astype(np.float32), 0, -1) * 255 + 0.5, 0, 255).astype(np.uint8)
    d8 = np.clip(x[3].astype(np.float32) * 255 + 0.5, 0, 255).astype(np.uint8)
    return {f"{k:06d}.rgb.jpg": _encode(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), ".jpg",
                                        (cv2.IMWRITE_JPEG_QUALITY, QUALITY)),
            f"{k:06d}.depth.png": _encode(d8, ".png"), f"{k:06d}.label.png": _encode(y, ".png")}


def spread_order(n: int) -> list[int]:
    """0 .. n-1 in van der Corput order (0, n/2, n/4, 3n/4, ...): every prefix is spread over the range."""
    seen, out, r = set(), [], 0
    while len(out) < n and r < 64 * n:
        x, f, v = r, 0.5, 0.0
        while x:
            v += f * (x & 1)
            x, f = x >> 1, f / 2
        i = min(int(v * n), n - 1)
        if i not in seen:
            seen.add(i)
            out.append(i)
        r += 1
    return out + [i for i in range(n) if i not in seen]


def pack(data, out, split: str = "train", budget_mb: float = 30.0, fruit_instances: bool = True,
         overwrite: bool = False) -> dict:
    """Write a pack of ``data``'s ``split`` (several datasets joined by commas) to ``out`` (``.tvpack``),
    taking frames evenly spread over each dataset until ``budget_mb`` would be passed; returns its meta."""
    from ..outputs import write_atomic
    from . import annotations_sha256
    from .targets import dataset_frames

    out = Path(out)
    if out.suffix != SUFFIX:
        raise ValueError(f"{out}: a training pack's name ends in {SUFFIX}")
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; refusing to overwrite it (--overwrite replaces it)")
    names = [d.strip() for d in str(data).split(",") if d.strip()]
    sets = [dataset_frames(n, split, fruit=True, fruit_instances=fruit_instances) for n in names]
    paths = [p for _, _, p in sets]
    # each dataset's frames in a spread-out order (any prefix covers the whole split), the datasets interleaved by
    # the share taken of each, so that a budget cut keeps every dataset's share and its spread
    order = sorted(((r / len(xs), j, i) for j, (xs, _, _) in enumerate(sets) for r, i in enumerate(spread_order(len(xs)))))
    files: dict[str, bytes] = {}
    budget, used, taken = budget_mb * 2**20, 0, []
    for _, j, i in order:
        f = _frame_files(len(taken), sets[j][0][i], sets[j][1][i])
        size = sum(len(v) for v in f.values())
        if used + size > budget:
            break
        files.update(f)
        used += size
        taken.append((j, i))
    of = sum(len(xs) for xs, _, _ in sets)
    meta = {"format": FORMAT, "data": str(data), "split": split, "fruit_instances": bool(fruit_instances),
            "frames": len(taken), "of": of,
            "frames_per_dataset": [sum(1 for j, _ in taken if j == k) for k in range(len(sets))], "bytes": used,
            "sources": [[j, i] for j, i in taken],  # (dataset, frame of its split) of each packed frame, in order
            "jpeg_quality": QUALITY,
            "depth": "uint8 = depth / 1.5 m * 255", "datasets": [str(p) for p in paths],
            "annotations_sha256": annotations_sha256(paths)}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        z.writestr("meta.json", json.dumps(meta, indent=1))
        for name in sorted(files):
            z.writestr(name, files[name])
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, buf.getvalue())
    return meta


def load_pack(path) -> tuple[list[np.ndarray], list[np.ndarray], dict]:
    """(inputs [(4, H, W) float16], labels [(H, W) uint8], meta) of a pack (see :func:`pack`)."""
    import cv2

    from ..data.errors import DatasetError

    path = Path(path)
    try:
        z = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as e:
        raise DatasetError(path, "<file>", f"not a training pack: {e}") from None
    with z:
        try:
            meta = json.loads(z.read("meta.json"))
        except (KeyError, ValueError) as e:
            raise DatasetError(path, "meta.json", f"missing or not JSON: {e}") from None
        if meta.get("format") != FORMAT:
            raise DatasetError(path, "meta.json:format", f"{meta.get('format')!r}, expected {FORMAT!r}")
        keys = sorted({n.split(".")[0] for n in z.namelist() if n != "meta.json"})
        xs, ys = [], []
        for k in keys:
            def read(name, flag):
                img = cv2.imdecode(np.frombuffer(z.read(name), np.uint8), flag)
                if img is None:
                    raise DatasetError(path, name, "cannot be decoded")
                return img
            try:
                rgb = read(f"{k}.rgb.jpg", cv2.IMREAD_COLOR)[..., ::-1]
                d8 = read(f"{k}.depth.png", cv2.IMREAD_UNCHANGED)
                y = read(f"{k}.label.png", cv2.IMREAD_UNCHANGED)
            except KeyError as e:
                raise DatasetError(path, str(e), "missing from the pack") from None
            x = np.empty((4, *y.shape), np.float16)
            x[:3] = np.moveaxis(rgb, -1, 0) / np.float32(255)
            x[3] = d8 / np.float32(255)
            xs.append(x)
            ys.append(y)
    if not xs:
        raise DatasetError(path, "<frames>", "the pack holds no frame")
    return xs, ys, meta


__all__ = ["pack", "load_pack", "SUFFIX"]
