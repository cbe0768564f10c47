"""A tuning set for the real-photo detector's input size: 2 x 2 mosaics of a box-only split's photos on a
1024 x 768 canvas (each photo scaled to fit its quarter), so that fruits are as small relative to the frame
as in a photo of a whole truss at a long side of 1024 px. Made from the val split only (tuning never sees test).

    .venv/bin/python tools/mosaic_val.py --data tomato-real-v1 --split val --out .cache/datasets/tomato-real-v1-mosaic-val
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from tomatovision.data import load
from tomatovision.data.cards import resolve
from tomatovision.data.schema import CATEGORIES
from tomatovision.outputs import atomic_dir

W, H = 1024, 768


def build(data: str, split: str, out: Path, seed: int = 0) -> Path:
    ds = load(resolve(data)).split(split)
    order = np.random.default_rng(seed).permutation(len(ds))
    images, anns = [], []
    with atomic_dir(out, overwrite=True) as tmp:
        (tmp / "rgb").mkdir()
        for k in range(0, len(order) - 3, 4):
            canvas = np.full((H, W, 3), 114, np.uint8)
            img_id = len(images) + 1
            for q, i in enumerate(order[k:k + 4]):
                s = ds[int(i)]
                rgb = s.frame.rgb
                f = min((H // 2) / rgb.shape[0], (W // 2) / rgb.shape[1])
                nh, nw = int(round(rgb.shape[0] * f)), int(round(rgb.shape[1] * f))
                oy, ox = (q // 2) * (H // 2), (q % 2) * (W // 2)
                canvas[oy:oy + nh, ox:ox + nw] = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_AREA)
                for inst in s.instances:
                    x, y, w, h = (v * f for v in inst.bbox)
                    anns.append({"id": len(anns) + 1, "image_id": img_id, "category_id": 1,
                                 "bbox": [x + ox, y + oy, w, h], "area": w * h, "iscrowd": 0})
            name = f"rgb/{img_id:06d}.png"
            cv2.imwrite(str(tmp / name), cv2.cvtColor(canvas, cv2.COLOR_RGB2BGR))
            images.append({"id": img_id, "file_name": name, "width": W, "height": H, "split": split})
        doc = {"info": {"format": "tomatovision", "format_version": 1, "masks": False,
                        "source": {"type": "mosaic", "data": str(data), "split": split, "seed": seed}},
               "licenses": [], "images": images, "annotations": anns, "categories": CATEGORIES}
        (tmp / "annotations.json").write_text(json.dumps(doc))
    load(out)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="tomato-real-v1")
    ap.add_argument("--split", default="val")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    print(build(a.data, a.split, a.out))
