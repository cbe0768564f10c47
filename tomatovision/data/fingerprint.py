"""A dataset's identity that survives CPU differences (docs/format.md, "Fingerprint and verify").

A byte checksum of regenerated data is a checksum of a CPU: OpenCV's and OpenBLAS's SIMD paths move a few RGB
pixels by one level and zlib's the PNG bytes. The fingerprint keeps instead

- **labels**, compared exactly: image records (ids, files, splits, sizes, intrinsics), categories, instance ids,
  classes, fruit ids, attributes, and per fruit its approach label, peduncle category, type and ripeness;
- **geometry** of every fruit label, rounded to the annotations' own resolution (1 um, 1e-6 deg);
- **masks**: per instance its area and box;
- **frames**: per image and per block of a 4 x 4 grid, the mean of each RGB channel and, of the depth, the count
  of valid pixels, their mean and their range.

``verify`` compares a built dataset with a fingerprint (or, with ``against``, pixel by pixel with another built
dataset) and says what differs and by how much; ``TOLERANCES`` are the limits, justified in docs/format.md.
"""
from __future__ import annotations

import gzip
import hashlib
import json
import os
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import DatasetError
from .loader import Dataset, load, read_depth, read_rgb

FINGERPRINT_VERSION = 1
GRID = (4, 4)  # rows, columns of the blocks of the frame statistics

TOLERANCES = {
    "geometry_m": 2e-6,  # fruit centre, semi-axes, distance, radius (m): two steps of the stored 1 um
    "geometry_unit": 2e-6,  # growth-axis components: two steps of the stored 1e-6
    "geometry_deg": 2e-5,  # phi, theta, peduncle angle (deg): two steps of the stored 1e-6 deg + float noise
    "clearance_m": 1e-4,  # clearances are stored at 0.1 mm: one step
    "visible_fraction": 0.005,  # visible pixels / silhouette: follows the mask tolerance
    "mask_area_rel": 0.005,  # |d area| <= 0.5 % of the area (at least 1 px: a pixel is the quantum)
    "bbox_px": 1.0,  # each box coordinate
    "rgb_block_mean": 0.1,  # levels: 1920 level-pixels of a 160 x 120 block (simulated other CPUs: <= 0.021)
    "depth_valid_rel": 0.001,  # valid pixels per block: 0.1 % of the block's pixels (at least 1)
    "depth_block_mean_mm": 0.1,  # mean valid depth per block, plus what the changed valid pixels can move it
    # pixel comparison with another built dataset (verify --against)
    "rgb_levels": 2, "rgb_fraction": 0.999,  # RGB within 2 levels on >= 99.9 % of pixels
    "depth_mm": 0.1, "depth_fraction": 0.999,  # depth within 0.1 mm on >= 99.9 % of valid pixels
}

FRUIT_LABEL_FIELDS = ("approach", "category", "fruit_type", "ripeness")
FRUIT_GEOMETRY = (("center", "geometry_m"), ("semi_axes", "geometry_m"), ("growth_axis", "geometry_unit"),
                  ("phi_deg", "geometry_deg"), ("theta_deg", "geometry_deg"), ("distance_m", "geometry_m"),
                  ("radius_m", "geometry_m"), ("peduncle_angle_deg", "geometry_deg"),
                  ("visible_fraction", "visible_fraction"), ("clearance_m", "clearance_m"))
FRAME_KEYS = ("rgb_mean", "depth_valid", "depth_mean_mm", "depth_range_mm")


# ---- computing ---------------------------------------------------------------------------------------------------

def _edges(n: int, k: int) -> np.ndarray:
    return np.linspace(0, n, k + 1).astype(int)[:-1]


def _block_sums(a: np.ndarray, grid=GRID) -> np.ndarray:
    """Sums over the blocks of a grid: (rows, cols, ...) of a (H, W, ...) float64 array."""
    return np.add.reduceat(np.add.reduceat(a, _edges(a.shape[0], grid[0]), 0), _edges(a.shape[1], grid[1]), 1)


def _block_extrema(d: np.ndarray, valid: np.ndarray, grid=GRID) -> np.ndarray:
    """max - min of the valid values per block (0 where a block has none)."""
    hi = np.maximum.reduceat(np.maximum.reduceat(np.where(valid, d, -np.inf), _edges(d.shape[0], grid[0]), 0),
                             _edges(d.shape[1], grid[1]), 1)
    lo = np.minimum.reduceat(np.minimum.reduceat(np.where(valid, d, np.inf), _edges(d.shape[0], grid[0]), 0),
                             _edges(d.shape[1], grid[1]), 1)
    return np.where(np.isfinite(hi - lo), hi - lo, 0.0)


def frame_stats(ds: Dataset, rec: dict) -> dict:
    """Block statistics of one image: RGB channel means (levels), depth valid count, mean and range (mm)."""
    rgb = read_rgb(ds.image_root / rec["file_name"], "file_name").astype(np.float64)
    h, w = rgb.shape[:2]
    n_px = np.diff(np.append(_edges(h, GRID[0]), h))[:, None] * np.diff(np.append(_edges(w, GRID[1]), w))[None]
    out = {"rgb_mean": np.round(_block_sums(rgb) / n_px[..., None], 3).ravel().tolist()}
    if "depth_file" in rec:
        units = read_depth(ds.image_root / rec["depth_file"], "depth_file")
        mm = units.astype(np.float64) * (float(rec["intrinsics"]["depth_scale"]) * 1000.0)
        valid = units > 0
        n = _block_sums(valid.astype(np.float64))
        s = _block_sums(np.where(valid, mm, 0.0))
        out["depth_valid"] = n.astype(int).ravel().tolist()
        out["depth_mean_mm"] = np.round(np.divide(s, n, out=np.zeros_like(s), where=n > 0), 3).ravel().tolist()
        out["depth_range_mm"] = np.round(_block_extrema(mm, valid), 3).ravel().tolist()
    return out


def _fruit_row(a: dict) -> dict:
    f = a["fruit_3d"]
    return {"fruit_id": int(a["fruit_id"]), "image_id": int(a["image_id"]),
            **{k: f.get(k) for k in FRUIT_LABEL_FIELDS},
            **{k: f.get(k) for k, _ in FRUIT_GEOMETRY}}


def _instance_key(a: dict, names: dict[int, str], seen: Counter) -> str:
    """A key that names an instance without its running id: image, class, fruit and ordinal."""
    base = f"image {a['image_id']} {names.get(a['category_id'], a['category_id'])}"
    base += f" of fruit {a['fruit_id']}" if a.get("fruit_id") is not None else ""
    seen[base] += 1
    return base if seen[base] == 1 else f"{base} #{seen[base]}"


def labels_digest(fp: dict) -> str:
    """sha256 of the exact label part of a fingerprint (the same on every CPU)."""
    lab = {"images": fp["images"], "categories": fp["categories"],
           "instances": {k: {f: v[f] for f in ("id", "category_id", "fruit_id", "iscrowd", "attributes")}
                         for k, v in fp["instances"].items()},
           "fruits": {k: {f: v[f] for f in ("image_id", *FRUIT_LABEL_FIELDS)} for k, v in fp["fruits"].items()}}
    return hashlib.sha256(json.dumps(lab, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def fingerprint(root: str | Path, frames: bool = True, workers: int = 4, dataset=None) -> dict:
    """The fingerprint of a built dataset folder (validated by ``load`` first); ``frames=False`` leaves out the
    image statistics (no image is decoded). ``dataset``: the folder's Dataset, already loaded (not read again)."""
    ds = dataset if dataset is not None else load(root, check_images=frames)
    names = dict(ds.cat_names)
    images = {str(r["id"]): {"file_name": r["file_name"], "split": r.get("split"), "width": r["width"],
                             "height": r["height"], "depth_file": r.get("depth_file"),
                             "intrinsics": r.get("intrinsics")} for r in ds.images}
    instances, fruits, seen = {}, {}, Counter()
    for rec in ds.images:
        for a in ds.anns.get(rec["id"], []):
            instances[_instance_key(a, names, seen)] = {
                "id": a["id"], "category_id": a["category_id"], "fruit_id": a.get("fruit_id"),
                "iscrowd": a.get("iscrowd", 0), "attributes": a.get("attributes"), "area": a.get("area"),
                "bbox": [round(float(b), 2) for b in a["bbox"]]}
            if "fruit_3d" in a:
                row = _fruit_row(a)
                fruits[str(row.pop("fruit_id"))] = row
    stats = []
    if frames:
        with ThreadPoolExecutor(max(1, workers)) as pool:  # cv2 decodes outside the GIL
            stats = list(pool.map(lambda r: frame_stats(ds, r), ds.images))
    fp = {"fingerprint_version": FINGERPRINT_VERSION, "grid": list(GRID),
          "info": {k: ds.doc.get("info", {}).get(k) for k in ("card", "generator", "version", "seed", "camera",
                                                                 "frames")},
          "counts": {"images": len(ds.images), "instances": len(instances), "fruit_labels": len(fruits),
                     "by_class": dict(sorted(Counter(names[v["category_id"]] for v in instances.values()).items()))},
          "categories": [[c, n] for c, n in sorted(names.items())], "images": images,
          "instances": instances, "fruits": fruits,
          "frames": {str(r["id"]): s for r, s in zip(ds.images, stats)}}
    fp["labels_sha256"] = labels_digest(fp)
    return fp


def write_fingerprint(fp: dict, path: str | Path) -> Path:
    """Write a fingerprint (gzip-compressed JSON when the name ends in .gz) atomically."""
    path = Path(path)
    data = json.dumps(fp, sort_keys=True, separators=(",", ":")).encode()
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(gzip.compress(data, mtime=0) if path.suffix == ".gz" else data)
    os.replace(tmp, path)
    return path


def read_fingerprint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "<file>", "fingerprint file not found")
    try:
        raw = path.read_bytes()
        fp = json.loads(gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else raw)
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(path, "<json>", f"not a readable fingerprint: {e}") from None
    if not isinstance(fp, dict) or fp.get("fingerprint_version") != FINGERPRINT_VERSION:
        raise DatasetError(path, "fingerprint_version",
                           f"expected {FINGERPRINT_VERSION}, got {fp.get('fingerprint_version') if isinstance(fp, dict) else fp!r}")
    for key in ("images", "instances", "fruits", "frames", "categories", "labels_sha256"):
        if key not in fp:
            raise DatasetError(path, key, "missing")
    return fp


# ---- comparing ---------------------------------------------------------------------------------------------------

@dataclass
class Check:
    """One part of a verification: within tolerance or not, a one-line summary and the first differences."""

    name: str
    ok: bool
    summary: str
    details: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        head = f"{self.name}: {self.summary}" + ("" if self.ok else "  [BEYOND TOLERANCE]")
        shown = self.details[:8]
        more = [f"    ... and {len(self.details) - 8} more"] if len(self.details) > 8 else []
        return "\n".join([head, *(f"    {d}" for d in shown), *more])


@dataclass
class Verification:
    """The result of ``verify``: the checks and whether all are within tolerance."""

    dataset: str
    reference: str
    checks: list[Check]
    labels_sha256: str = ""

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]

    def __str__(self) -> str:
        verdict = "within tolerance" if self.ok else f"BEYOND TOLERANCE ({', '.join(c.name for c in self.failed)})"
        return "\n".join([f"verify {self.dataset} against {self.reference}", *(f"  {c}" for c in self.checks),
                          f"verify: {verdict}"])

    def to_dict(self) -> dict:
        return {"dataset": self.dataset, "reference": self.reference, "ok": self.ok,
                "labels_sha256": self.labels_sha256,
                "checks": [{"name": c.name, "ok": c.ok, "summary": c.summary, "details": c.details[:20]}
                           for c in self.checks]}


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def _check_labels(built: dict, ref: dict) -> Check:
    d: list[str] = []
    if built["categories"] != ref["categories"]:
        d.append(f"categories {built['categories']} != {ref['categories']}")
    for part, what in (("images", "image"), ("instances", "instance"), ("fruits", "fruit label")):
        b, r = built[part], ref[part]
        d += [f"{what} {k}: missing (in the reference, not in the dataset)" for k in r if k not in b]
        d += [f"{what} {k}: extra (in the dataset, not in the reference)" for k in b if k not in r]
        fields = {"images": None, "instances": ("id", "category_id", "fruit_id", "iscrowd", "attributes"),
                  "fruits": ("image_id", *FRUIT_LABEL_FIELDS)}[part]
        for k in b.keys() & r.keys():
            for f in fields or r[k].keys():
                if b[k].get(f) != r[k].get(f):
                    d.append(f"{what} {k}: {f} {b[k].get(f)!r}, reference {r[k].get(f)!r}")
    c = built["counts"]
    summary = (f"identical ({c['images']} images, {c['instances']} instances, {c['fruit_labels']} fruit labels)"
               if not d else f"{len(d)} differences")
    return Check("labels", not d, summary, sorted(d))


def _diff(a, b) -> float:
    """Largest absolute difference of two numbers, lists or dicts of numbers (inf where shapes differ)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return max((_diff(a.get(k), b.get(k)) for k in a.keys() | b.keys()), default=0.0)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return max((_diff(x, y) for x, y in zip(a, b)), default=0.0) if len(a) == len(b) else float("inf")
    if a is None and b is None:
        return 0.0
    try:
        return abs(float(a) - float(b))
    except (TypeError, ValueError):
        return float("inf")


def _check_geometry(built: dict, ref: dict) -> Check:
    d, worst, n_diff = [], defaultdict(float), 0
    for k in built["fruits"].keys() & ref["fruits"].keys():
        b, r = built["fruits"][k], ref["fruits"][k]
        moved = False
        for f, tol in FRUIT_GEOMETRY:
            e = _diff(b.get(f), r.get(f))
            if e > 0:
                moved = True
                worst[f] = max(worst[f], e)
            if e > TOLERANCES[tol]:
                d.append(f"fruit {k} (image {r['image_id']}): {f} {b.get(f)}, reference {r.get(f)} "
                         f"(differs by {_fmt(e)}; tolerance {TOLERANCES[tol]:g})")
        n_diff += moved
    if not n_diff:
        return Check("geometry", True, "identical")
    w = ", ".join(f"{f} <= {_fmt(v)}" for f, v in sorted(worst.items()))
    return Check("geometry", not d, f"{n_diff} fruits differ ({w})", sorted(d))


def _check_masks(built: dict, ref: dict) -> Check:
    d, n_diff, max_px, max_rel = [], 0, 0.0, 0.0
    for k in built["instances"].keys() & ref["instances"].keys():
        b, r = built["instances"][k], ref["instances"][k]
        da = _diff(b["area"], r["area"])
        db = _diff(b["bbox"], r["bbox"])
        if da or db:
            n_diff += 1
            max_px, max_rel = max(max_px, da), max(max_rel, da / max(float(r["area"] or 0), 1.0))
        if da > max(TOLERANCES["mask_area_rel"] * float(r["area"] or 0), 1.0):
            d.append(f"instance {k}: area {b['area']} px, reference {r['area']} px")
        if db > TOLERANCES["bbox_px"]:
            d.append(f"instance {k}: bbox {b['bbox']}, reference {r['bbox']}")
    if not n_diff:
        return Check("masks", True, "identical")
    return Check("masks", not d, f"{n_diff} instances differ by <= {max_px:.0f} px (<= {100 * max_rel:.2f} % of "
                                 f"area; tolerance {100 * TOLERANCES['mask_area_rel']:g} %)", sorted(d))


def _check_frames(built: dict, ref: dict) -> list[Check]:
    rgb_d, dep_d = [], []
    rgb_n = dep_n = blocks = 0
    rgb_max = dep_max = 0.0
    for k in built["frames"].keys() & ref["frames"].keys():
        b, r = built["frames"][k], ref["frames"][k]
        e = np.abs(np.subtract(b["rgb_mean"], r["rgb_mean"])) if len(b["rgb_mean"]) == len(r["rgb_mean"]) \
            else np.array([np.inf])
        blocks += e.size
        rgb_n += int((e > 0).sum())
        rgb_max = max(rgb_max, float(e.max(initial=0)))
        if (e > TOLERANCES["rgb_block_mean"]).any():
            rgb_d.append(f"image {k}: {int((e > TOLERANCES['rgb_block_mean']).sum())} block means differ by up to "
                         f"{_fmt(float(e.max()))} levels")
        if "depth_valid" in r:
            if "depth_valid" not in b:
                dep_d.append(f"image {k}: no depth")
                continue
            nb, nr = np.asarray(b["depth_valid"], float), np.asarray(r["depth_valid"], float)
            px = np.asarray(built["images"][k]["width"] * built["images"][k]["height"] / np.prod(built["grid"]))
            dn = np.abs(nb - nr)
            dm = np.abs(np.subtract(b["depth_mean_mm"], r["depth_mean_mm"]))
            allowed = TOLERANCES["depth_block_mean_mm"] + dn / np.maximum(nr, 1) * np.asarray(r["depth_range_mm"])
            dep_n += int(((dn > 0) | (dm > 0)).sum())
            dep_max = max(dep_max, float(dm.max(initial=0)))
            if (dn > np.maximum(TOLERANCES["depth_valid_rel"] * px, 1)).any():
                dep_d.append(f"image {k}: valid depth pixels per block differ by up to {int(dn.max())}")
            if (dm > allowed).any():
                dep_d.append(f"image {k}: mean depth of a block differs by {_fmt(float(dm.max()))} mm")
    rgb = Check("RGB", not rgb_d, "identical" if not rgb_n else
                f"{rgb_n} of {blocks} block means differ, by <= {_fmt(rgb_max)} levels "
                f"(tolerance {TOLERANCES['rgb_block_mean']:g})", rgb_d)
    dep = Check("depth", not dep_d, "identical" if not dep_n else
                f"{dep_n} block statistics differ (means by <= {_fmt(dep_max)} mm)", dep_d)
    return [rgb, dep]


def compare(built: dict, ref: dict, dataset: str = "dataset", reference: str = "reference") -> Verification:
    """Compare two fingerprints part by part (labels exactly, the rest within ``TOLERANCES``)."""
    checks = [_check_labels(built, ref), _check_geometry(built, ref), _check_masks(built, ref),
              *_check_frames(built, ref)]
    return Verification(dataset, reference, checks, built["labels_sha256"])


def compare_pixels(root: str | Path, other: str | Path) -> list[Check]:
    """Pixel by pixel against another built copy: RGB levels, depth (mm) and each instance's mask."""
    a, b = load(root), load(other)
    by_id = {r["id"]: r for r in b.images}
    rgb_px = rgb_bad = rgb_tot = dep_px = dep_bad = dep_tot = 0
    rgb_max = dep_max = 0.0
    details: dict[str, list[str]] = {"RGB": [], "depth": [], "masks": []}
    mask_n = mask_worst = 0
    for i, rec in enumerate(a.images):
        if rec["id"] not in by_id:
            continue
        r2 = by_id[rec["id"]]
        x = read_rgb(a.image_root / rec["file_name"], "file_name").astype(int)
        y = read_rgb(b.image_root / r2["file_name"], "file_name").astype(int)
        if x.shape != y.shape:
            details["RGB"].append(f"image {rec['id']}: size {x.shape} vs {y.shape}")
            continue
        e = np.abs(x - y).max(-1)
        rgb_tot += e.size
        rgb_px += int((e > 0).sum())
        rgb_bad += int((e > TOLERANCES["rgb_levels"]).sum())
        rgb_max = max(rgb_max, float(e.max()))
        if "depth_file" in rec and "depth_file" in r2:
            s1 = float(rec["intrinsics"]["depth_scale"]) * 1000
            s2 = float(r2["intrinsics"]["depth_scale"]) * 1000
            d1 = read_depth(a.image_root / rec["depth_file"], "depth_file").astype(float) * s1
            d2 = read_depth(b.image_root / r2["depth_file"], "depth_file").astype(float) * s2
            valid = (d1 > 0) | (d2 > 0)
            e = np.where((d1 > 0) & (d2 > 0), np.abs(d1 - d2), np.inf)[valid]
            dep_tot += e.size
            dep_px += int((e > 0).sum())
            dep_bad += int((e > TOLERANCES["depth_mm"]).sum())
            dep_max = max(dep_max, float(e[np.isfinite(e)].max(initial=0)))
        sa, sb = a.sample(rec), b.sample(r2)
        for ia, ib in zip(sa.instances, sb.instances):
            n = int((ia.mask ^ ib.mask).sum())
            if n:
                mask_n += 1
                mask_worst = max(mask_worst, n)
                if n > max(TOLERANCES["mask_area_rel"] * ia.area, 1):
                    details["masks"].append(f"image {rec['id']} {ia.class_name}: {n} of {ia.area} px differ")
    out = []
    ok = rgb_bad <= (1 - TOLERANCES["rgb_fraction"]) * rgb_tot
    out.append(Check("RGB pixels", ok and not details["RGB"], "identical" if not rgb_px else
                     f"{rgb_px} of {rgb_tot} pixels differ, by <= {rgb_max:.0f} levels "
                     f"({rgb_bad} by more than {TOLERANCES['rgb_levels']})", details["RGB"]))
    ok = dep_bad <= (1 - TOLERANCES["depth_fraction"]) * max(dep_tot, 1)
    out.append(Check("depth pixels", ok, "identical" if not dep_px else
                     f"{dep_px} of {dep_tot} valid pixels differ (finite differences <= {dep_max:.3g} mm; "
                     f"{dep_bad} by more than {TOLERANCES['depth_mm']} mm or valid in one only)"))
    out.append(Check("mask pixels", not details["masks"], "identical" if not mask_n else
                     f"{mask_n} instances differ by <= {mask_worst} px", details["masks"]))
    return out


def verify(root: str | Path, reference: dict | str | Path, name: str | None = None) -> Verification:
    """Verify a built dataset against a fingerprint (a dict or a file) or another built dataset (a folder:
    then pixel by pixel too)."""
    built = fingerprint(root)
    other = Path(reference) if not isinstance(reference, dict) and Path(reference).is_dir() else None
    if isinstance(reference, dict):
        ref, ref_name = reference, "the given fingerprint"
    elif other is not None:
        ref, ref_name = fingerprint(other), str(other)
    else:
        ref, ref_name = read_fingerprint(reference), str(reference)
    v = compare(built, ref, name or str(root), ref_name)
    if other is not None:
        v.checks += compare_pixels(root, other)
    return v
