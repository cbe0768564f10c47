"""Instance annotations and predictions (COCO RLE masks, xywh boxes)."""
from __future__ import annotations

from collections import Counter

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np
from pycocotools import mask as mask_utils

CLASSES = ("fruit", "peduncle", "main_stem", "calyx", "leaf")
CORE_CLASSES = ("fruit", "peduncle", "main_stem")


def coco_rle(rle: dict) -> dict:
    """The RLE as pycocotools takes it (``counts`` bytes); a copy, the input is not changed."""
    c = rle["counts"]
    return {**rle, "counts": c.encode("ascii") if isinstance(c, str) else c}


def stored_rle(rle: dict) -> dict:
    """The RLE as it is stored and compared (``{size, counts}`` with str counts, json-serialisable)."""
    c = rle["counts"]
    return {"size": [int(s) for s in rle["size"]], "counts": c.decode("ascii") if isinstance(c, bytes) else c}


def encode_mask(mask: np.ndarray) -> dict:
    """Binary (H, W) mask to a COCO RLE dict with a str ``counts`` (json-serialisable)."""
    m = mask.view(np.uint8) if mask.dtype == bool else mask.astype(np.uint8)
    rle = mask_utils.encode(np.asfortranarray(m))
    return {**rle, "counts": rle["counts"].decode("ascii")}


def rle_string_counts(counts: str | bytes) -> np.ndarray:
    """The run lengths of a compressed COCO RLE string (pycocotools' rleFrString, vectorised); ValueError when it
    is not one (a character outside '0'..'o', a truncated last run, a negative run length)."""
    b = counts.encode("ascii") if isinstance(counts, str) else bytes(counts)  # UnicodeEncodeError is a ValueError
    c = np.frombuffer(b, np.uint8).astype(np.int64) - 48
    if c.size == 0:
        return np.zeros(0, np.int64)
    if ((c < 0) | (c > 63)).any():
        raise ValueError("characters outside the RLE alphabet '0'..'o'")
    more = (c & 0x20) != 0
    if more[-1]:
        raise ValueError("the last run is truncated")
    end = np.flatnonzero(~more)  # last character of each run
    start = np.concatenate([[0], end[:-1] + 1])
    group = np.repeat(np.arange(end.size), end - start + 1)
    shift = 5 * (np.arange(c.size) - start[group])
    if shift.max(initial=0) > 55:
        raise ValueError("a run length does not fit in 64 bits")
    val = np.zeros(end.size, np.int64)
    np.add.at(val, group, (c & 0x1F) << shift)
    neg = (c[end] & 0x10) != 0  # sign bit of each run's last 5-bit chunk
    val = np.where(neg, val - (np.int64(1) << (5 * (end - start + 1))), val)
    x = val.copy()
    if x.size > 2:  # runs after the second are stored as differences to the run two before
        x[3::2] = val[1] + np.cumsum(val[3::2])
        x[2::2] = np.cumsum(val[2::2])
    if (x < 0).any():
        raise ValueError("a negative run length")
    return x


def check_rle(rle: dict, h: int, w: int) -> None:
    """ValueError unless ``rle`` (str / bytes counts) is a valid compressed RLE of an h x w mask: its runs must
    sum to h * w (pycocotools decodes a short string from uninitialised memory)."""
    total = int(rle_string_counts(rle["counts"]).sum())
    if total != h * w:
        raise ValueError(f"run lengths sum to {total}, not h * w = {h * w}")


def decode_mask(rle: dict) -> np.ndarray:
    """COCO RLE dict (str or bytes counts) to a boolean (H, W) mask."""
    return mask_utils.decode(coco_rle(rle)).astype(bool)


def mask_bbox(mask: np.ndarray) -> tuple[float, float, float, float]:
    """Tight xywh box of a binary mask in COCO pixel-edge coordinates; zeros when empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return (0.0, 0.0, 0.0, 0.0)
    return (float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1))


@dataclass
class Instance:
    """One object: class name, RLE mask, xywh box, score (None for ground truth), linked fruit_id."""

    class_name: str
    rle: dict
    bbox: tuple[float, float, float, float]
    score: float | None = None
    fruit_id: int | None = None
    id: int | None = None
    attributes: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.class_name not in CLASSES:
            raise ValueError(f"unknown class {self.class_name!r}; known: {CLASSES}")

    def __repr__(self) -> str:
        x, y, w, h = self.bbox
        extra = "".join(f", {k}={v!r}" for k, v in (("score", None if self.score is None else round(self.score, 3)),
                                                    ("fruit_id", self.fruit_id), ("id", self.id)) if v is not None)
        return f"Instance({self.class_name!r}, bbox=({x:.0f}, {y:.0f}, {w:.0f}, {h:.0f}), area={self.area:.0f}{extra})"

    @classmethod
    def from_mask(cls, class_name: str, mask: np.ndarray, **kw) -> "Instance":
        rle = encode_mask(mask)
        return cls(class_name, rle, tuple(float(x) for x in mask_utils.toBbox(coco_rle(rle))), **kw)

    @property
    def mask(self) -> np.ndarray:
        return decode_mask(self.rle)

    @property
    def area(self) -> float:
        return float(mask_utils.area(coco_rle(self.rle)))


@dataclass
class Instances:
    """The instances of one image, in order."""

    items: list[Instance] = field(default_factory=list)
    image_size: tuple[int, int] | None = None  # (height, width)

    def __len__(self) -> int:
        return len(self.items)

    def __repr__(self) -> str:
        counts = Counter(i.class_name for i in self.items)
        size = "" if self.image_size is None else f", image_size={tuple(self.image_size)}"
        return f"Instances({len(self)}: {', '.join(f'{n} {c}' for c, n in counts.items()) or 'none'}{size})"

    def __iter__(self) -> Iterator[Instance]:
        return iter(self.items)

    def __getitem__(self, i: int) -> Instance:
        return self.items[i]

    def append(self, inst: Instance) -> None:
        self.items.append(inst)

    def of_class(self, name: str) -> list[Instance]:
        return [i for i in self.items if i.class_name == name]

    def class_mask(self, name: str) -> np.ndarray:
        """Union of the masks of one class (H, W) bool."""
        if self.image_size is None:
            raise ValueError("image_size is needed to build an empty class mask")
        out = np.zeros(self.image_size, bool)
        for inst in self.of_class(name):
            out |= inst.mask
        return out

    def by_fruit(self, fruit_id: int, name: str = "fruit") -> Instance | None:
        for i in self.items:
            if i.class_name == name and i.fruit_id == fruit_id:
                return i
        return None
