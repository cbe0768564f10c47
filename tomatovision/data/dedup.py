"""Near-duplicate photos and a split that keeps them on one side.

Two photos are linked when either test says they show the same scene:
- ``phash``, the DCT perceptual hash (Zauner 2010, as in the ``imagehash`` library): the 32 x 32 grey image's
  2-D DCT-II, its 8 x 8 lowest frequencies, each bit = coefficient above their median; linked at a Hamming
  distance <= ``DEFAULT_MAX_DISTANCE``. It catches re-encodings and crops, not a camera moved a few cm;
- ``embed``, ImageNet EfficientNet-Lite0 features (global average pool, L2-normalised; the locked
  ``efficientnet-lite0-pytorch-model`` weights); linked at cosine >= ``DEFAULT_MIN_COSINE``. It catches photos
  taken seconds apart from a moved camera (on tomato-detection-voc every pair >= 0.83 looked at was one scene).
A group is a connected component of links (union-find); ``group_split`` assigns whole groups to train / val /
test.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

HASH_BITS = 64
DEFAULT_MAX_DISTANCE = 10
DEFAULT_MIN_COSINE = 0.80
EMBED_SIZE = 224


def phash(path: str | Path) -> int:
    """64-bit DCT perceptual hash of an image file (bit 63 = the DC term's comparison)."""
    from PIL import Image
    from scipy.fft import dctn

    with Image.open(path) as im:
        g = np.asarray(im.convert("L").resize((32, 32), Image.Resampling.LANCZOS), np.float64)
    low = dctn(g, type=2, norm="ortho")[:8, :8].ravel()
    bits = low > np.median(low)
    return int("".join("1" if b else "0" for b in bits), 2)


def embed(paths: list[str | Path]) -> np.ndarray:
    """(N, 320) L2-normalised ImageNet EfficientNet-Lite0 features of the images (224 x 224, ImageNet mean /
    std), for near-duplicate search."""
    import torch
    from PIL import Image

    from ..models.backbones import efficientnet_lite

    net = efficientnet_lite("lite0").eval()
    mean = torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1)
    out = []
    with torch.inference_mode():
        for p in paths:
            with Image.open(p) as im:
                x = np.asarray(im.convert("RGB").resize((EMBED_SIZE, EMBED_SIZE), Image.Resampling.BILINEAR),
                               np.float32) / 255.0
            t = (torch.from_numpy(x).permute(2, 0, 1) - mean) / std
            f = net.extract_features(t[None]).mean((2, 3))[0]
            out.append(torch.nn.functional.normalize(f, dim=0).numpy())
    return np.stack(out) if out else np.zeros((0, 320), np.float32)


def groups(hashes: list[int], max_distance: int = DEFAULT_MAX_DISTANCE, features: np.ndarray | None = None,
           min_cosine: float = DEFAULT_MIN_COSINE) -> list[int]:
    """Group index of every image: connected components of 'Hamming distance <= max_distance' or (with
    ``features``) 'cosine >= min_cosine' (numbered by first member, so the numbering is deterministic)."""
    n = len(hashes)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    h = np.array([[(x >> s) & 1 for s in range(HASH_BITS)] for x in hashes], np.uint8).reshape(n, HASH_BITS)
    for i in range(n):
        d = (h[i + 1:] != h[i]).sum(axis=1)
        near = d <= max_distance
        if features is not None:
            near |= features[i + 1:] @ features[i] >= min_cosine
        for j in np.nonzero(near)[0]:
            a, b = find(i), find(i + 1 + int(j))
            if a != b:
                parent[max(a, b)] = min(a, b)
    roots, out = {}, []
    for i in range(n):
        out.append(roots.setdefault(find(i), len(roots)))
    return out


def group_split(group_of: list[int], preferred: list[str]) -> list[str]:
    """A split per item such that every group lies in one split.

    Each group takes the split most of its members had in ``preferred`` (the source's split; ties: the rarer
    of the tied splits, in ``test``, ``val``, ``train`` order), so a source split without near-duplicates is
    kept as it is and only linked photos move."""
    order = ("test", "val", "train")
    members: dict[int, list[int]] = {}
    for i, g in enumerate(group_of):
        members.setdefault(g, []).append(i)
    out = [""] * len(group_of)
    for g, idx in members.items():
        votes = {s: sum(preferred[i] == s for i in idx) for s in order}
        best = max(votes.values())
        choice = next(s for s in order if votes[s] == best)
        for i in idx:
            out[i] = choice
    return out
