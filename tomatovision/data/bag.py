"""Import RGB-D recordings (ROS 1 ``.bag`` incl. RealSense recordings, ROS 2 bag folders) as unlabelled datasets.

``import_bag(bag, out)`` reads a colour topic, an aligned depth topic and the colour stream's ``camera_info``
through ``rosbags`` (pure Python; ``pip install 'rosbags>=0.11'``), pairs each colour frame with the depth frame
nearest in time (header stamps) within ``max_skew_ms``, and writes a tomatovision dataset with ``DatasetWriter``:
RGB PNGs, uint16 depth PNGs in units of ``intrinsics.depth_scale``, per-image intrinsics, no annotations.
The output folder is built beside ``out`` and renamed into place when complete (``outputs.atomic_dir``).

Topics, when not given: colour = the Image (or CompressedImage) topic whose name contains ``color`` and not
``depth`` (RealSense: ``/device_0/sensor_1/Color_0/image/data``, ROS wrapper: ``/camera/color/image_raw``);
depth = the Image topic containing ``aligned_depth_to_color``. Depth that is not aligned to colour (the wrapper's
``/camera/depth/image_rect_raw``, RealSense's ``Depth_0``) is refused: pixel (u, v) of such depth is not pixel
(u, v) of the colour image. ``camera_info`` = the CameraInfo topic sharing the colour topic's namespace.

The two passes over the bag keep memory small: the first reads only the header stamps (parsed from the raw
bytes), the second deserialises only the messages of the selected pairs.
"""
from __future__ import annotations

import os
import re
import struct
import sys
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..camera import CAMERA_MODELS, CameraIntrinsics
from ..frame import RGBDFrame
from .errors import DatasetError

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
IMAGE_TYPES = (IMAGE, COMPRESSED)
INSTALL_HINT = ("importing bags needs the rosbags package (pure Python): .venv/bin/pip install 'rosbags>=0.11' "
                "(it is in the test extra: .venv/bin/pip install -e '.[test]')")
# colour encoding -> (channels, cv2 conversion to RGB or None)
COLOR_ENCODINGS = {"rgb8": (3, None), "bgr8": (3, cv2.COLOR_BGR2RGB), "rgba8": (4, cv2.COLOR_RGBA2RGB),
                   "bgra8": (4, cv2.COLOR_BGRA2RGB), "mono8": (1, cv2.COLOR_GRAY2RGB), "8uc1": (1, cv2.COLOR_GRAY2RGB)}
DEPTH16 = ("16uc1", "mono16", "type_16uc1")  # RealSense recordings store Z16 as mono16
DEPTH32F = ("32fc1", "type_32fc1")
DEFAULT_DEPTH_SCALE_16 = 1e-3  # ROS convention for 16UC1 depth (millimetres) and RealSense's default depth unit
DEFAULT_DEPTH_SCALE_32F = 1e-4  # 32FC1 metres are stored as 0.1 mm units (up to 6.5535 m)
DEPTH_UNITS_TOPIC = re.compile(r"/option/Depth[ _]Units/value$", re.IGNORECASE)
COMPRESSED_DEPTH_HEADER = 12  # compressed_depth_image_transport's ConfigHeader before the PNG


class RosbagsMissing(ImportError):
    """The optional rosbags package is not installed (the message says how to install it)."""


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise RosbagsMissing(INSTALL_HINT) from None
    return AnyReader, AnyReaderError, Stores, get_typestore


@dataclass
class BagImportReport:
    """What ``import_bag`` wrote, what it skipped (by reason) and how fast."""

    path: Path
    bag: Path
    frames: int = 0
    size: tuple[int, int] = (0, 0)
    seconds: float = 0.0
    topics: dict = field(default_factory=dict)
    encodings: dict = field(default_factory=dict)
    depth_scale: float = 0.0
    depth_scale_source: str = ""
    time_range_s: tuple[float, float] | None = None
    skipped: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def __str__(self) -> str:
        t = self.topics
        lines = [f"wrote {self.path}: {self.frames} frames {self.size[0]}x{self.size[1]} from {self.bag} "
                 f"in {self.seconds:.1f} s ({self.fps:.1f} frames/s)",
                 f"  colour {t.get('color')} ({self.encodings.get('color')}), depth {t.get('depth')} "
                 f"({self.encodings.get('depth')}, depth_scale {self.depth_scale:g} m: {self.depth_scale_source}), "
                 f"intrinsics {t.get('camera_info')}"]
        if self.time_range_s is not None:
            lines.append(f"  frames from {self.time_range_s[0]:.3f} s to {self.time_range_s[1]:.3f} s of the bag")
        n = sum(self.skipped.values())
        lines.append(f"  skipped {n} colour frames" + (": " + ", ".join(f"{k}: {v}" for k, v in self.skipped.items()
                                                                        if v) if n else ""))
        lines += [f"  note: {x}" for x in self.notes]
        return "\n".join(lines)


def bag_paths(path: str | Path) -> tuple[list[Path], str]:
    """The paths ``AnyReader`` takes for a bag, and its kind (``rosbag1`` / ``rosbag2``)."""
    p = Path(path)
    if not p.exists():
        raise DatasetError(p, "<bag>", "not found (expected a ROS 1 .bag file or a ROS 2 bag folder)")
    if p.is_file():
        if p.suffix.lower() == ".bag":
            return [p], "rosbag1"
        if p.name == "metadata.yaml" or (p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file()):
            return [p.parent], "rosbag2"
        raise DatasetError(p, "<bag>", "not a bag: expected a ROS 1 .bag file or a ROS 2 bag folder "
                                       "(metadata.yaml with .db3 or .mcap files)")
    if (p / "metadata.yaml").is_file():
        return [p], "rosbag2"
    bags = sorted(x.name for x in p.glob("*.bag"))
    hint = f"; it holds ROS 1 bags {bags[:5]}: pass one of them" if bags else ""
    raise DatasetError(p, "metadata.yaml", f"not a ROS 2 bag folder (no metadata.yaml){hint}")


def _stamp(raw, is2: bool) -> int:
    """header.stamp (ns) from a serialised message that starts with a std_msgs/Header (Image, CompressedImage)."""
    b = bytes(raw[:12])
    if len(b) < 12:
        return 0
    if is2:  # CDR: 4-byte encapsulation header (byte 1: 1 = little endian), then int32 sec, uint32 nanosec
        sec, nsec = struct.unpack("<iI" if b[1] & 1 else ">iI", b[4:12])
    else:  # ROS 1: uint32 seq, uint32 secs, uint32 nsecs
        sec, nsec = struct.unpack("<II", b[4:12])
    return sec * 1_000_000_000 + nsec


def _list(topics: dict, types=IMAGE_TYPES) -> list[str]:
    return sorted(t for t, i in topics.items() if i.msgtype in types)


def _named(bag, topics: dict, name: str, option: str, types, what: str) -> str:
    if name not in topics:
        raise DatasetError(bag, option, f"topic {name!r} is not in the bag; its {what} topics: "
                                        f"{_list(topics, types) or 'none'}")
    if topics[name].msgtype not in types:
        raise DatasetError(bag, option, f"topic {name} is {topics[name].msgtype}, not {' or '.join(types)}")
    return name


def _prefer_raw(cands: list[str], topics: dict, bag, role: str, option: str) -> str:
    raw = [t for t in cands if topics[t].msgtype == IMAGE]
    pick = raw or cands
    if len(pick) > 1:
        raise DatasetError(bag, option, f"several {role} topics: {pick}; pass {option} to choose one")
    return pick[0]


def select_topics(bag, topics: dict, color: str | None, depth: str | None, info: str | None) -> dict:
    """{'color', 'depth', 'camera_info'} topic names (given or auto-detected); DatasetError naming what is wrong."""
    images = _list(topics)
    if not images:
        raise DatasetError(bag, "topics", f"no sensor_msgs/Image or CompressedImage topic in the bag; its topics: "
                                          f"{sorted(topics) or 'none'}")
    if color is not None:
        color = _named(bag, topics, color, "--color-topic", IMAGE_TYPES, "image")
    else:
        cands = [t for t in images if re.search("colou?r", t, re.I) and "depth" not in t.lower()
                 and not t.endswith(("/theora", "/compressedDepth"))]
        if not cands:
            raise DatasetError(bag, "--color-topic", f"no colour image topic (a name containing 'color'); image "
                                                     f"topics: {images}; pass --color-topic")
        color = _prefer_raw(cands, topics, bag, "colour", "--color-topic")
    if depth is not None:
        depth = _named(bag, topics, depth, "--depth-topic", IMAGE_TYPES, "image")
    else:
        cands = [t for t in images if "aligned_depth_to_color" in t.lower() and not t.endswith(("/theora",))
                 and (topics[t].msgtype == IMAGE or t.endswith("/compressedDepth"))]
        if not cands:
            other = [t for t in images if "depth" in t.lower() and t != color]
            if other:
                raw = [t for t in other if topics[t].msgtype == IMAGE] or other
                raise DatasetError(bag, raw[0], f"depth is not aligned to colour: the bag has depth topics {other} "
                                   f"but none aligned to the colour stream {color} (its pixels would not be the "
                                   f"colour image's); the depth must be aligned to colour: record with align_depth "
                                   f"(realsense2_camera align_depth:=true / align_depth.enable:=true, topic "
                                   f".../aligned_depth_to_color/image_raw), or pass --depth-topic if it is aligned")
            raise DatasetError(bag, "--depth-topic", f"no depth image topic in the bag; image topics: {images}")
        depth = _prefer_raw(cands, topics, bag, "aligned depth", "--depth-topic")
    if depth == color:
        raise DatasetError(bag, "--depth-topic", f"{depth} is also the colour topic")
    infos = _list(topics, (CAMERA_INFO,))
    if info is not None:
        info = _named(bag, topics, info, "--info-topic", (CAMERA_INFO,), "CameraInfo")
    else:
        info = _match_info(color, depth, infos)
        if info is None:
            raise DatasetError(bag, "camera_info", f"no sensor_msgs/CameraInfo for the colour stream {color} "
                               f"(CameraInfo topics in the bag: {infos or 'none'}); the intrinsics come from it: "
                               f"record the colour camera_info, or pass --info-topic")
    return {"color": color, "depth": depth, "camera_info": info}


def _match_info(color: str, depth: str, infos: list[str]) -> str | None:
    """The CameraInfo topic in the colour topic's namespace: the one sharing most leading name parts, at least up
    to the part naming the colour stream (``/camera/color/image_raw`` -> ``/camera/color/camera_info``, RealSense
    ``.../Color_0/image/data`` -> ``.../Color_0/info/camera_info``; without such a part: the topic's own folder);
    else the aligned depth's (the same intrinsics). Never the unaligned depth's (``/camera/depth/camera_info``)."""
    for image, mark in ((color, "colou?r"), (depth, "aligned_depth_to_colou?r")):
        parts = image.strip("/").split("/")
        named = [k for k, x in enumerate(parts) if re.search(mark, x, re.I)]
        if image == depth and not named:
            continue
        need = named[-1] + 1 if named else len(parts) - 1
        best, best_n = None, 0
        for t in infos:
            q = t.strip("/").split("/")
            n = next((k for k, (a, b) in enumerate(zip(parts, q)) if a != b), min(len(parts), len(q)))
            if n > best_n:
                best, best_n = t, n
        if best is not None and best_n >= max(1, need):
            return best
    return None


def _intrinsics(bag, topic: str, msg, depth_scale: float, model: str, size: tuple[int, int]) -> CameraIntrinsics:
    """From a CameraInfo; ``size`` (the colour image's) stands in for a width/height of 0 (not filled in)."""
    k = list(msg.K if hasattr(msg, "K") else msg.k)  # ROS 1 K, ROS 2 k: row-major 3x3
    if len(k) != 9 or not any(k):
        raise DatasetError(bag, f"{topic}.K", "camera matrix is all zeros (camera not calibrated)")
    w, h = (int(msg.width), int(msg.height)) if msg.width and msg.height else size
    try:
        return CameraIntrinsics(float(k[0]), float(k[4]), float(k[2]), float(k[5]), w, h, float(depth_scale), model)
    except ValueError as e:
        raise DatasetError(bag, f"{topic}.K", str(e)) from None


def _pixels(msg, dtype, channels: int) -> np.ndarray:
    """An Image's data as (H, W[, C]), honouring step (row padding) and is_bigendian."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    row = w * channels * dt.itemsize
    data = np.frombuffer(memoryview(msg.data), np.uint8)
    if step < row or data.size < step * h:
        raise ValueError(f"data holds {data.size} bytes, {h} rows of step {step} need {step * h} "
                         f"({row} bytes a row for {w} pixels)")
    a = np.ascontiguousarray(data[: step * h].reshape(h, step)[:, :row]).view(dt)
    a = a.astype(dt.newbyteorder("="), copy=False)
    return a.reshape((h, w) if channels == 1 else (h, w, channels))


def decode_color(msg, msgtype: str) -> np.ndarray:
    """RGB uint8 (H, W, 3); ValueError for an unsupported encoding, None for an undecodable compressed frame."""
    if msgtype == COMPRESSED:
        fmt = str(msg.format).lower()
        if fmt and not any(x in fmt for x in ("jpeg", "jpg", "png")):
            raise ValueError(f"compressed format {msg.format!r} is not supported (jpeg or png)")
        img = cv2.imdecode(np.frombuffer(memoryview(msg.data), np.uint8), cv2.IMREAD_COLOR)
        return None if img is None else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    enc = str(msg.encoding).lower()
    if enc not in COLOR_ENCODINGS:
        raise ValueError(f"encoding {msg.encoding!r} is not supported (rgb8, bgr8, rgba8, bgra8, mono8)")
    channels, conv = COLOR_ENCODINGS[enc]
    a = _pixels(msg, np.uint8, channels)
    return np.ascontiguousarray(a) if conv is None else cv2.cvtColor(a, conv)


def decode_depth(msg, msgtype: str) -> tuple[np.ndarray | None, str]:
    """(uint16 units or float32 metres, 'u16' | 'f32'); ValueError for an unsupported encoding."""
    if msgtype == COMPRESSED:
        fmt = str(msg.format)
        if "compresseddepth" not in fmt.lower() or not fmt.lower().startswith(DEPTH16):
            raise ValueError(f"compressed depth format {fmt!r} is not supported (16UC1 compressedDepth png, "
                             f"or raw 16UC1 / 32FC1 Images)")
        data = bytes(msg.data)
        at = data.find(b"\x89PNG")
        img = None if at < 0 else cv2.imdecode(np.frombuffer(data[at:], np.uint8), cv2.IMREAD_UNCHANGED)
        return (img if img is not None and img.dtype == np.uint16 and img.ndim == 2 else None), "u16"
    enc = str(msg.encoding).lower()
    if enc in DEPTH16:
        return _pixels(msg, np.uint16, 1), "u16"
    if enc in DEPTH32F:
        return _pixels(msg, np.float32, 1), "f32"
    raise ValueError(f"encoding {msg.encoding!r} is not supported for depth (16UC1 / mono16 in depth units, "
                     f"32FC1 in metres)")


def _camera_from_name(name: str) -> str | None:
    m = re.search(r"\bD4(05|35)", name.upper())
    return None if m is None else f"d4{m.group(1)}"


def import_bag(bag: str | Path, out: str | Path, *, color_topic: str | None = None, depth_topic: str | None = None,
               info_topic: str | None = None, stride: int = 1, start: float | None = None, end: float | None = None,
               max_frames: int | None = None, split: str | None = None, depth_scale: float | None = None,
               max_skew_ms: float = 20.0, camera: str | None = None, overwrite: bool = False,
               progress: bool = False) -> BagImportReport:
    """Write the colour + aligned depth frames of a bag as an unlabelled dataset in ``out`` (see the module doc).

    ``stride`` keeps every N-th colour/depth pair, ``start``/``end`` are seconds from the bag's start (bag time of
    the colour message), ``max_frames`` caps the count. ``depth_scale`` is the metres per unit of the written depth
    PNGs: for 16-bit depth it is what the source units are (default: a RealSense recording's Depth Units option,
    else 0.001 m), for 32FC1 depth (metres) the unit it is stored in (default 1e-4 m). ``camera`` sets
    ``intrinsics.model`` (a name in ``CAMERA_MODELS`` gives the evaluations its depth-noise model; default: the
    RealSense device name if the recording has it, else ``pinhole``). OutputError for a bad ``out``,
    DatasetError (naming the bag and the topic or field) for bad input, RosbagsMissing without rosbags.
    """
    from ..outputs import atomic_dir

    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames}")
    if max_skew_ms <= 0:
        raise ValueError(f"max_skew_ms must be positive, got {max_skew_ms}")
    if depth_scale is not None and not 0 < depth_scale <= 1:
        raise ValueError(f"depth_scale must be in (0, 1] metres per unit, got {depth_scale}")
    if start is not None and end is not None and end <= start:
        raise ValueError(f"end ({end} s) must be after start ({start} s)")
    AnyReader, AnyReaderError, Stores, get_typestore = _rosbags()
    t_begin = time.perf_counter()
    paths, kind = bag_paths(bag)
    bag = Path(bag)
    typestore = get_typestore(Stores.ROS2_HUMBLE if kind == "rosbag2" else Stores.ROS1_NOETIC)
    with atomic_dir(out, overwrite, inputs=(bag,)) as tmp:
        try:
            with AnyReader(paths, default_typestore=typestore) as reader:
                report = _import(reader, bag, kind, Path(tmp), Path(out), dict(
                    color_topic=color_topic, depth_topic=depth_topic, info_topic=info_topic, stride=stride,
                    start=start, end=end, max_frames=max_frames, split=split, depth_scale=depth_scale,
                    max_skew_ms=max_skew_ms, camera=camera, progress=progress))
        except AnyReaderError as e:
            raise DatasetError(bag, "<bag>", f"cannot read the bag: {e}") from None
    report.path = Path(out)
    report.seconds = time.perf_counter() - t_begin
    return report


def _scan(reader, bag: Path, conns: dict, color: str, depth: str, info: str):
    """Pass 1: bag times and header stamps of the colour and depth messages (not deserialised), the camera_infos
    (bag time, message) and the RealSense option / device topics (Depth Units, Name)."""
    seen: dict[str, list[tuple[int, int]]] = {color: [], depth: []}
    infos, extra_topics = [], {}
    for conn, t, raw in reader.messages(connections=conns[color] + conns[depth] + conns[info]):
        if conn.topic == info:
            infos.append((t, reader.deserialize(raw, conn.msgtype)))
        else:
            seen[conn.topic].append((t, _stamp(raw, reader.is2)))
    if not infos:
        raise DatasetError(bag, info, "the camera_info topic has no message")
    for name, ti in reader.topics.items():
        if (DEPTH_UNITS_TOPIC.search(name) and ti.msgtype == "std_msgs/msg/Float32") or \
                (re.fullmatch(r"/device_\d+/info", name) and ti.msgtype == "diagnostic_msgs/msg/KeyValue"):
            for conn, t, raw in reader.messages(connections=ti.connections):
                extra_topics.setdefault(name, []).append(reader.deserialize(raw, conn.msgtype))
    if not seen[color]:
        raise DatasetError(bag, color, "the colour topic has no message")
    if not seen[depth]:
        raise DatasetError(bag, depth, "the depth topic has no message")
    return seen, infos, extra_topics


def _camera(extra_topics: dict, o: dict, report) -> tuple[list[float], str]:
    """The recording's Depth Units values and the camera model (``--camera``, else the device's name, else
    "pinhole"); a note in ``report`` when the model has no depth-noise model."""
    # a Float32: its shortest decimal (1e-4, not 9.9999997e-05)
    units = [float(str(np.float32(m.data))) for name, ms in extra_topics.items() if DEPTH_UNITS_TOPIC.search(name)
             for m in ms]
    names = [str(m.value) for name, ms in extra_topics.items() if name.endswith("/info") for m in ms
             if str(m.key).lower() == "name"]
    model = o["camera"] or next((c for c in map(_camera_from_name, names) if c), None) or "pinhole"
    if model not in CAMERA_MODELS and model != "pinhole":
        report.notes.append(f"camera {model!r} has no depth-noise model ({sorted(CAMERA_MODELS)})")
    return units, model


def _notes(report, state: dict, infos: list, intr_cache: dict) -> None:
    """The report's notes on what was kept as recorded: clipped depth, lens distortion, changing intrinsics."""
    if state["clipped"]:
        report.notes.append(f"{state['clipped']} depth pixels beyond {65535 * state['scale']:g} m were set to 0 "
                            f"(no reading); pass --depth-scale 0.001 to keep depth up to 65.5 m")
    d0 = infos[0][1]
    dist = [float(x) for x in (d0.D if hasattr(d0, "D") else d0.d)]
    if any(dist):
        report.notes.append(f"camera_info has {d0.distortion_model} distortion {[round(x, 5) for x in dist]}: "
                            f"images are stored as recorded; tomatovision assumes pinhole (undistorted) images")
    if len({(intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height) for intr in intr_cache.values()}) > 1:
        report.notes.append("camera_info changes during the recording: each image has the intrinsics in force "
                            "at its time")


def _pair(bag: Path, depth: str, times, rel, duration_s: float, o: dict) -> tuple[list[tuple[int, int]], dict]:
    """Colour frames (index into the colour messages) paired with the nearest depth frame (index into the depth
    messages) within ``--max-skew-ms``, in time order, after ``--start/--end``, ``--stride`` and
    ``--max-frames``; and the counts of colour frames each rule skipped. ``times``: (colour, depth) pairing times
    (ns); ``rel``: each colour frame's bag time from the start (s)."""
    ct, dt = times
    skipped = {}
    keep = np.ones(len(ct), bool)
    if o["start"] is not None:
        keep &= rel >= o["start"]
    if o["end"] is not None:
        keep &= rel < o["end"]
    if o["start"] is not None or o["end"] is not None:
        skipped["outside --start/--end"] = int((~keep).sum())
    idx = np.flatnonzero(keep)
    if idx.size == 0:
        raise DatasetError(bag, "--start/--end", f"no colour frame from {o['start'] or 0:g} s to "
                           f"{'the end' if o['end'] is None else format(o['end'], 'g') + ' s'}; the bag lasts "
                           f"{duration_s:.3f} s")
    idx = idx[np.argsort(ct[idx], kind="stable")]
    dorder = np.argsort(dt, kind="stable")
    ds = dt[dorder]
    j = np.searchsorted(ds, ct[idx])
    lo, hi = np.clip(j - 1, 0, len(ds) - 1), np.clip(j, 0, len(ds) - 1)
    near = np.where(np.abs(ds[lo] - ct[idx]) <= np.abs(ds[hi] - ct[idx]), lo, hi)
    skew = np.abs(ds[near] - ct[idx])
    ok = skew <= o["max_skew_ms"] * 1e6
    skipped[f"no depth within {o['max_skew_ms']:g} ms"] = int((~ok).sum())
    pairs = list(zip(idx[ok].tolist(), dorder[near[ok]].tolist()))
    if not pairs:
        med = float(np.median(skew)) / 1e6 if skew.size else float("nan")
        raise DatasetError(bag, depth, f"no colour frame has a depth frame within {o['max_skew_ms']:g} ms "
                           f"({idx.size} colour frames in range, {len(dt)} depth frames; the nearest depth is "
                           f"{med:.1f} ms away (median)); raise --max-skew-ms or check the time range")
    n = len(pairs)
    pairs = pairs[:: o["stride"]]
    if o["stride"] > 1:
        skipped[f"--stride {o['stride']}"] = n - len(pairs)
    if o["max_frames"] is not None and len(pairs) > o["max_frames"]:
        skipped[f"--max-frames {o['max_frames']}"] = len(pairs) - o["max_frames"]
        pairs = pairs[: o["max_frames"]]
    return pairs, skipped


def _import(reader, bag: Path, kind: str, tmp: Path, out: Path, o: dict) -> BagImportReport:
    from tqdm import tqdm

    from .loader import load
    from .writer import DatasetWriter

    topics = reader.topics
    sel = select_topics(bag, topics, o["color_topic"], o["depth_topic"], o["info_topic"])
    color, depth, info = sel["color"], sel["depth"], sel["camera_info"]
    is2 = reader.is2
    report = BagImportReport(out, bag, topics=sel)
    conns = {t: [c for c in reader.connections if c.topic == t] for t in (color, depth, info)}
    ctype, dtype_ = topics[color].msgtype, topics[depth].msgtype

    seen, infos, extra_topics = _scan(reader, bag, conns, color, depth, info)
    c_bt, c_st = (np.array(x, dtype=np.int64) for x in zip(*seen[color]))
    d_bt, d_st = (np.array(x, dtype=np.int64) for x in zip(*seen[depth]))
    use_stamps = bool((c_st > 0).all() and (d_st > 0).all())
    if not use_stamps:
        report.notes.append("messages without header stamps: colour and depth paired by bag time")
    t0 = int(reader.start_time)
    duration_s = (int(reader.end_time) - t0) / 1e9
    pairs, skipped = _pair(bag, depth, (c_st, d_st) if use_stamps else (c_bt, d_bt), (c_bt - t0) / 1e9,
                           duration_s, o)

    units, model = _camera(extra_topics, o, report)

    # pass 2: deserialise and write the selected pairs
    need: dict[tuple, list[int]] = {}
    for k, (ci, di) in enumerate(pairs):
        need.setdefault((color, int(c_bt[ci]), int(c_st[ci])), []).append(k)
        need.setdefault((depth, int(d_bt[di]), int(d_st[di])), []).append(k)
    t_lo = int(min(min(c_bt[ci], d_bt[di]) for ci, di in pairs))
    t_hi = int(max(max(c_bt[ci], d_bt[di]) for ci, di in pairs)) + 1
    info_t = np.array([t for t, _ in infos], dtype=np.int64)
    intr_cache: dict[int, CameraIntrinsics] = {}
    state = {"scale": None, "scale_source": "", "kind": None, "clipped": 0}
    writer = DatasetWriter(tmp)
    rgbs: dict[int, np.ndarray] = {}
    depths: dict[int, np.ndarray] = {}
    written, undecodable = set(), {"colour": 0, "depth": 0}
    times = []

    def scale_for(kind_: str) -> float:
        if state["kind"] is None:
            state["kind"] = kind_
            if o["depth_scale"] is not None:
                state["scale"], state["scale_source"] = o["depth_scale"], "--depth-scale"
            elif kind_ == "u16" and units:
                state["scale"] = units[0]
                state["scale_source"] = "the recording's Depth Units option"
            elif kind_ == "u16":
                state["scale"] = DEFAULT_DEPTH_SCALE_16
                state["scale_source"] = "16-bit depth read as millimetres (the ROS / RealSense default)"
            else:
                state["scale"] = DEFAULT_DEPTH_SCALE_32F
                state["scale_source"] = "32FC1 metres stored as 0.1 mm units (up to 6.5535 m)"
            if not 0 < state["scale"] <= 1:
                raise DatasetError(bag, "depth_scale", f"{state['scale']} m per unit is outside (0, 1]")
        elif state["kind"] != kind_:
            raise DatasetError(bag, depth, "depth messages change between 16-bit units and 32-bit metres")
        return state["scale"]

    def intrinsics_at(t: int, size: tuple[int, int]) -> CameraIntrinsics:
        i = max(int(np.searchsorted(info_t, t, side="right")) - 1, 0)
        if i not in intr_cache:
            intr_cache[i] = _intrinsics(bag, info, infos[i][1], state["scale"], model, size)
        return intr_cache[i]

    def write(k: int) -> None:
        rgb, d = rgbs.pop(k), depths.pop(k)
        ci, di = pairs[k]
        h, w = rgb.shape[:2]
        if d.shape != (h, w):
            raise DatasetError(bag, depth, f"depth is {d.shape[1]}x{d.shape[0]} but the colour images ({color}) "
                               f"are {w}x{h}: the depth must be aligned to colour (same size)")
        intr = intrinsics_at(int(c_bt[ci]), (w, h))
        if (intr.width, intr.height) != (w, h):
            raise DatasetError(bag, f"{info}.width/height", f"camera_info is {intr.width}x{intr.height} but the "
                               f"colour images ({color}) are {w}x{h}")
        if state["kind"] == "u16":
            depth_m = d.astype(np.float32) * np.float32(state["scale"])
        else:
            depth_m = np.where(np.isfinite(d) & (d > 0), d, 0).astype(np.float32)
            state["clipped"] += int((np.rint(depth_m / state["scale"]) > 65535).sum())
        frame = RGBDFrame(rgb, depth_m, intr, k + 1)
        rel_s = (int(c_bt[ci]) - t0) / 1e9
        extra = {"stamp_ns": int(c_st[ci]), "depth_stamp_ns": int(d_st[di]), "time_s": round(rel_s, 6)}
        # DatasetWriter.add without instances, its PNG encoding (most of the time; OpenCV and NumPy release the
        # GIL) on worker threads, at most 2 per worker in flight
        rec = writer.images[writer.record_image(frame, k + 1, o["split"], extra)]
        while len(inflight) >= 2 * workers:
            inflight.popleft().result()
            bar.update(1)
        inflight.append(pool.submit(writer.write_pngs, frame, rec))
        written.add(k)
        times.append(rel_s)
        report.size = (w, h)

    bar = tqdm(total=len(pairs), desc="import bag", unit="frame", disable=not o["progress"], file=sys.stderr)
    workers = max(1, min(4, os.cpu_count() or 1))
    pool, inflight = ThreadPoolExecutor(workers), deque()
    try:
        for conn, t, raw in reader.messages(connections=conns[color] + conns[depth], start=t_lo, stop=t_hi):
            ks = need.pop((conn.topic, t, _stamp(raw, is2)), None)
            if not ks:
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            role = "color" if conn.topic == color else "depth"
            report.encodings.setdefault(role, str(msg.format if conn.msgtype == COMPRESSED else msg.encoding))
            try:
                if conn.topic == color:
                    arr = decode_color(msg, ctype)
                else:
                    arr, kind_ = decode_depth(msg, dtype_)
            except ValueError as e:
                raise DatasetError(bag, conn.topic, str(e)) from None
            if arr is None:
                undecodable["colour" if conn.topic == color else "depth"] += len(ks)
                continue
            if conn.topic == depth:
                scale_for(kind_)
            for k in ks:
                (rgbs if conn.topic == color else depths)[k] = arr
                if k in rgbs and k in depths:
                    write(k)
        while inflight:
            inflight.popleft().result()
            bar.update(1)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    for what, v in undecodable.items():
        if v:
            skipped[f"undecodable {what} image"] = v
    if not written:
        raise DatasetError(bag, color, "no frame could be decoded")
    writer.images.sort(key=lambda r: r["id"])
    _notes(report, state, infos, intr_cache)
    report.frames = len(written)
    report.skipped = {k: v for k, v in skipped.items() if v}
    report.depth_scale, report.depth_scale_source = state["scale"], state["scale_source"]
    report.time_range_s = (round(min(times), 6), round(max(times), 6))
    writer.info = {
        "description": f"unlabelled RGB-D frames imported from {bag.name}",
        "source": {"type": kind, "file": str(bag.resolve()), "topics": sel, "encodings": report.encodings,
                   "camera_model": model, "stride": o["stride"], "start_s": o["start"], "end_s": o["end"],
                   "max_frames": o["max_frames"], "max_skew_ms": o["max_skew_ms"],
                   "time_range_s": list(report.time_range_s), "bag_duration_s": round(duration_s, 6),
                   "paired_by": "header stamps" if use_stamps else "bag time",
                   "depth_scale": state["scale"], "depth_scale_source": state["scale_source"],
                   "frames": report.frames, "skipped": report.skipped, "notes": report.notes}}
    writer.close()
    load(tmp, strict=True, check_images=False)  # the written dataset loads (a bug here is not the user's data)
    return report

