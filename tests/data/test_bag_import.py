"""``dataset import bag``: tiny ROS 1 (RealSense and ROS-wrapper layouts) and ROS 2 bags written with rosbags."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

pytest.importorskip("rosbags")

from rosbags.typesys import Stores, get_typestore  # noqa: E402

from tomatovision.cli import main  # noqa: E402
from tomatovision.data import DatasetError, load  # noqa: E402
from tomatovision.data.bag import import_bag  # noqa: E402

from tests.data.bag_messages import message_builders  # noqa: E402

W, H = 64, 48
FX, FY, CX, CY = 60.0, 61.0, 31.5, 23.5
T0 = 1_700_000_000 * 10**9  # header stamps (ns)
WRAPPER = {"color": "/camera/color/image_raw", "depth": "/camera/aligned_depth_to_color/image_raw",
           "info": "/camera/color/camera_info", "depth_info": "/camera/aligned_depth_to_color/camera_info"}
UNALIGNED = {"color": "/camera/color/image_raw", "depth": "/camera/depth/image_rect_raw",
             "info": "/camera/color/camera_info", "depth_info": "/camera/depth/camera_info"}
REALSENSE = {"color": "/device_0/sensor_1/Color_0/image/data", "depth": "/device_0/sensor_0/Depth_0/image/data",
             "info": "/device_0/sensor_1/Color_0/info/camera_info",
             "depth_info": "/device_0/sensor_0/Depth_0/info/camera_info"}


def color_pixels(k: int, w: int = W, h: int = H) -> np.ndarray:
    """RGB of frame k: R = 4x, G = 5y, B = 10k."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([(4 * x) % 256, (5 * y) % 256, np.full_like(x, (10 * k) % 256)], -1).astype(np.uint8)


def depth_units(k: int, w: int = W, h: int = H) -> np.ndarray:
    """16-bit depth of frame k: 500 + 10k + x units; the top-left 4x4 corner is a hole (0)."""
    y, x = np.mgrid[0:h, 0:w]
    d = (500 + 10 * k + x).astype(np.uint16)
    d[:4, :4] = 0
    return d


def write_bag(path: Path, topics: dict = WRAPPER, ros2: bool = False, n: int = 6, fps: float = 10.0,
              color_enc: str = "rgb8", depth_enc: str = "16UC1", drop_depth=(), depth_skew_ms: float = 3.0,
              info: bool = True, depth_size=(W, H), depth_units_option: float | None = None,
              device_name: str | None = None, compressed_color: bool = False, w: int = W, h: int = H,
              corrupt=(), storage: str = "sqlite3", lz4: bool = False) -> Path:
    """A bag with n colour frames at fps, depth frames depth_skew_ms later (none for the frames in drop_depth),
    camera_info per frame; bag time = stamp + 5 ms (receive latency). Compressed colour frames in corrupt are
    cut short (undecodable); storage: ROS 2 sqlite3 or mcap; lz4: ROS 1 chunks compressed (as RealSense does)."""
    store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    T = store.types
    header, image, info_msg = message_builders(store, ros2)

    def camera_info(stamp, k, frame, size):
        return info_msg(stamp, k, frame, size, FX, FY, CX, CY)

    msgs = []  # (bag time, topic, msgtype, msg)
    for k in range(n):
        sc = T0 + int(k * 1e9 / fps)
        rgb = color_pixels(k, w, h)
        if compressed_color:
            ok, jpg = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            cm = T["sensor_msgs/msg/CompressedImage"](header=header(sc, k, "color"), format="rgb8; png compressed bgr8",
                                                      data=jpg.reshape(-1)[: 40 if k in corrupt else None])
            msgs.append((sc + 5_000_000, topics["color"], "sensor_msgs/msg/CompressedImage", cm))
        else:
            arr = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "rgba8": np.dstack([rgb, np.full((h, w), 255, np.uint8)]),
                   "mono8": rgb[..., 0]}[color_enc]
            msgs.append((sc + 5_000_000, topics["color"], "sensor_msgs/msg/Image", image(sc, k, "color", color_enc,
                                                                                        arr)))
        if info:
            msgs.append((sc + 5_000_000, topics["info"], "sensor_msgs/msg/CameraInfo",
                         camera_info(sc, k, "color", (w, h))))
        msgs.append((sc + 5_000_000, topics["depth_info"], "sensor_msgs/msg/CameraInfo",
                     camera_info(sc, k, "depth", depth_size)))
        if k in drop_depth:
            continue
        sd = sc + int(depth_skew_ms * 1e6)
        d = depth_units(k, *depth_size)
        darr = d if depth_enc in ("16UC1", "mono16") else (d.astype(np.float32) * np.float32(1e-3))
        msgs.append((sd + 5_000_000, topics["depth"], "sensor_msgs/msg/Image", image(sd, k, "depth", depth_enc, darr)))
    if depth_units_option is not None:
        msgs.append((T0, "/device_0/sensor_0/option/Depth Units/value", "std_msgs/msg/Float32",
                     T["std_msgs/msg/Float32"](data=depth_units_option)))
    if device_name is not None:
        msgs.append((T0, "/device_0/info", "diagnostic_msgs/msg/KeyValue",
                     T["diagnostic_msgs/msg/KeyValue"](key="Name", value=device_name)))
    msgs.sort(key=lambda m: m[0])
    if ros2:
        from rosbags.rosbag2 import StoragePlugin, Writer
        writer = Writer(path, version=9, storage_plugin=StoragePlugin[storage.upper()])
        ser = store.serialize_cdr
    else:
        from rosbags.rosbag1 import Writer
        writer, ser = Writer(path), store.serialize_ros1
        if lz4:
            writer.set_compression(Writer.CompressionFormat.LZ4)
    with writer:
        conns = {}
        for t, topic, typ, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=store)
            writer.write(conns[topic], t, ser(msg, typ))
    return path


def run_cli(*args):
    return CliRunner().invoke(main, ["dataset", "import", "bag", *map(str, args)], catch_exceptions=False)


# --- (a) ROS 1: ROS wrapper layout, RealSense layout ------------------------------------------------------------

def test_wrapper_layout_rgb_depth_intrinsics(tmp_path):
    bag = write_bag(tmp_path / "rec.bag", drop_depth={2})
    r = run_cli(bag, "--out", tmp_path / "ds", "--no-progress")
    assert r.exit_code == 0, r.output
    assert "5 frames 64x48" in r.output and "no depth within 20 ms: 1" in r.output and "frames/s" in r.output
    ds = load(tmp_path / "ds")
    assert len(ds) == 5 and not ds.anns
    for s, k in zip(ds, (0, 1, 3, 4, 5)):
        assert np.array_equal(s.frame.rgb, color_pixels(k))
        np.testing.assert_allclose(s.frame.depth, depth_units(k) * 1e-3, atol=1e-7)  # 16UC1 = millimetres
        intr = s.frame.intrinsics
        assert (intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height) == (FX, FY, CX, CY, W, H)
        assert intr.depth_scale == 1e-3 and intr.model == "pinhole"
    info = json.loads((tmp_path / "ds" / "annotations.json").read_text())["info"]["source"]
    assert info["type"] == "rosbag1" and info["file"] == str(bag.resolve())
    assert info["topics"] == {"color": WRAPPER["color"], "depth": WRAPPER["depth"], "camera_info": WRAPPER["info"]}
    assert info["depth_scale"] == 1e-3 and info["stride"] == 1 and info["paired_by"] == "header stamps"
    assert info["skipped"] == {"no depth within 20 ms": 1}
    assert info["encodings"] == {"color": "rgb8", "depth": "16UC1"}
    assert info["time_range_s"] == [0.0, 0.5]
    assert not list(tmp_path.glob(".ds.partial-*"))


def test_realsense_layout_depth_units_stride_time_range(tmp_path):
    bag = write_bag(tmp_path / "rs.bag", REALSENSE, n=10, depth_enc="mono16", color_enc="rgb8",
                    depth_units_option=1e-4, device_name="Intel RealSense D405")
    # RealSense recordings hold raw Depth_0, not aligned to colour: refused unless the user names it
    with pytest.raises(DatasetError, match="Depth_0.*not aligned to colour"):
        import_bag(bag, tmp_path / "x")
    rep = import_bag(bag, tmp_path / "ds", depth_topic=REALSENSE["depth"], stride=2, start=0.25, end=0.85)
    # colour frames at 0.005 + 0.1 k s from the bag start (its first message); in [0.25, 0.85): 3..8 -> 3, 5, 7
    assert rep.frames == 3 and rep.skipped == {"outside --start/--end": 4, "--stride 2": 3}
    assert rep.topics["camera_info"] == REALSENSE["info"]
    ds = load(tmp_path / "ds")
    assert [round(r["time_s"], 3) for r in ds.images] == [0.305, 0.505, 0.705]  # first message at 0
    for s, k in zip(ds, (3, 5, 7)):
        assert np.array_equal(s.frame.rgb, color_pixels(k))
        np.testing.assert_allclose(s.frame.depth, depth_units(k) * 1e-4, atol=1e-8)  # Depth Units option
        assert s.frame.intrinsics.depth_scale == 1e-4 and s.frame.intrinsics.model == "d405"
    src = ds.doc["info"]["source"]
    assert src["start_s"] == 0.25 and src["end_s"] == 0.85 and src["stride"] == 2
    assert src["depth_scale_source"] == "the recording's Depth Units option"
    rep = import_bag(bag, tmp_path / "ds2", depth_topic=REALSENSE["depth"], max_frames=4, depth_scale=1e-3)
    assert rep.frames == 4 and rep.skipped == {"--max-frames 4": 6} and rep.depth_scale == 1e-3


@pytest.mark.parametrize("enc", ["bgr8", "rgba8", "mono8"])
def test_colour_encodings(tmp_path, enc):
    bag = write_bag(tmp_path / "rec.bag", n=2, color_enc=enc)
    import_bag(bag, tmp_path / "ds")
    rgb = load(tmp_path / "ds")[1].frame.rgb
    want = color_pixels(1)
    assert np.array_equal(rgb, np.repeat(want[..., :1], 3, -1) if enc == "mono8" else want)


def test_compressed_colour_and_float_depth(tmp_path):
    bag = write_bag(tmp_path / "rec.bag", n=3, compressed_color=True, depth_enc="32FC1")
    topic = WRAPPER["color"]  # a CompressedImage on the raw name is still found by "color"
    rep = import_bag(bag, tmp_path / "ds", color_topic=topic)
    assert rep.depth_scale == 1e-4 and "0.1 mm" in rep.depth_scale_source
    s = load(tmp_path / "ds")[2]
    assert np.array_equal(s.frame.rgb, color_pixels(2))
    np.testing.assert_allclose(s.frame.depth, depth_units(2) * 1e-3, atol=6e-5)


def test_undecodable_frame_is_counted_lz4_bag(tmp_path):
    bag = write_bag(tmp_path / "rec.bag", n=4, compressed_color=True, corrupt={1}, lz4=True)
    rep = import_bag(bag, tmp_path / "ds")
    assert rep.frames == 3 and rep.skipped == {"undecodable colour image": 1}
    ds = load(tmp_path / "ds")
    assert [r["id"] for r in ds.images] == [1, 3, 4] and ds.doc["info"]["source"]["skipped"] == rep.skipped
    assert np.array_equal(ds[1].frame.rgb, color_pixels(2))


def test_time_range_without_frames(tmp_path):
    bag = write_bag(tmp_path / "rec.bag", n=3)
    with pytest.raises(DatasetError, match=r"--start/--end: no colour frame from 5 s to the end; the bag lasts"):
        import_bag(bag, tmp_path / "ds", start=5)


def test_skew_tolerance(tmp_path):
    bag = write_bag(tmp_path / "rec.bag", n=4, depth_skew_ms=30.0)
    with pytest.raises(DatasetError, match="no colour frame has a depth frame within 20 ms"):
        import_bag(bag, tmp_path / "ds")
    assert import_bag(bag, tmp_path / "ds", max_skew_ms=35).frames == 4


# --- (b) ROS 2 ---------------------------------------------------------------------------------------------------

def test_ros2_bag(tmp_path):
    bag = write_bag(tmp_path / "rec2", ros2=True, n=5, color_enc="bgr8")
    r = run_cli(bag, "--out", tmp_path / "ds", "--split", "test", "--no-progress")
    assert r.exit_code == 0, r.output
    ds = load(tmp_path / "ds")
    assert len(ds) == 5 and {x["split"] for x in ds.images} == {"test"}
    s = ds[4]
    assert np.array_equal(s.frame.rgb, color_pixels(4))
    np.testing.assert_allclose(s.frame.depth, depth_units(4) * 1e-3, atol=1e-7)
    assert s.frame.intrinsics.fx == FX and s.frame.intrinsics.cy == CY
    assert ds.doc["info"]["source"]["type"] == "rosbag2"
    db3 = next(bag.glob("*.db3"))  # the storage file itself names its bag folder
    assert import_bag(db3, tmp_path / "ds2").frames == 5
    mcap = write_bag(tmp_path / "rec_mcap", ros2=True, n=3, storage="mcap")
    assert next(mcap.glob("*.mcap"))
    assert import_bag(mcap, tmp_path / "ds3").frames == 3
    assert np.array_equal(load(tmp_path / "ds3")[2].frame.rgb, color_pixels(2))


# --- (c), (d), (e) and other errors -------------------------------------------------------------------------------

def test_unaligned_depth_is_refused(tmp_path):
    bag = write_bag(tmp_path / "rec.bag", UNALIGNED, n=2)
    r = run_cli(bag, "--out", tmp_path / "ds", "--no-progress")
    assert r.exit_code == 1
    assert "/camera/depth/image_rect_raw" in r.output and "must be aligned to colour" in r.output
    assert "align_depth" in r.output and "--depth-topic" in r.output
    assert not (tmp_path / "ds").exists() and not list(tmp_path.glob(".ds.*"))


def test_missing_camera_info(tmp_path):
    topics = {**WRAPPER, "depth_info": "/camera/depth/camera_info"}  # only the unaligned depth's camera_info
    bag = write_bag(tmp_path / "rec.bag", topics, n=2, info=False)
    r = run_cli(bag, "--out", tmp_path / "ds", "--no-progress")
    assert r.exit_code == 1
    assert str(bag) in r.output and "camera_info" in r.output and "/camera/color/image_raw" in r.output
    assert "--info-topic" in r.output and not (tmp_path / "ds").exists()


def test_non_empty_out_refused(tmp_path):
    bag = write_bag(tmp_path / "rec.bag", n=2)
    out = tmp_path / "ds"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    r = run_cli(bag, "--out", out, "--no-progress")
    assert r.exit_code == 2 and "not empty" in r.output
    assert [p.name for p in out.iterdir()] == ["mine.txt"]
    r = run_cli(bag, "--out", out, "--overwrite", "--no-progress")
    assert r.exit_code == 0 and not (out / "mine.txt").exists() and len(load(out)) == 2


def test_bad_inputs(tmp_path):
    with pytest.raises(DatasetError, match="not found"):
        import_bag(tmp_path / "nope.bag", tmp_path / "ds")
    bag = write_bag(tmp_path / "rec.bag", n=2)
    with pytest.raises(DatasetError, match=r"'/cam/rgb' is not in the bag.*/camera/color/image_raw"):
        import_bag(bag, tmp_path / "ds", color_topic="/cam/rgb")
    with pytest.raises(DatasetError, match="--depth-topic.*CameraInfo"):
        import_bag(bag, tmp_path / "ds", depth_topic=WRAPPER["info"])
    small = write_bag(tmp_path / "small.bag", n=2, depth_size=(32, 24))
    with pytest.raises(DatasetError, match="depth is 32x24 but the colour images .* are 64x48"):
        import_bag(small, tmp_path / "ds")
    r = run_cli(tmp_path / "nope.bag", "--out", tmp_path / "ds")
    assert r.exit_code == 1 and "nope.bag" in r.output
    r = run_cli(bag, "--out", tmp_path / "ds", "--start", "2", "--end", "1")
    assert r.exit_code == 2 and "--end" in r.output
    assert not (tmp_path / "ds").exists() and not list(tmp_path.glob(".ds.*"))


def test_no_image_topic(tmp_path):
    from rosbags.rosbag1 import Writer

    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "empty.bag"
    with Writer(path) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        w.write(c, T0, store.serialize_ros1(store.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"))
    with pytest.raises(DatasetError, match=r"topics: no sensor_msgs/Image.*/chatter"):
        import_bag(path, tmp_path / "ds")


def test_missing_rosbags_says_how_to_install(monkeypatch, tmp_path):
    import sys

    for name in [m for m in sys.modules if m == "rosbags" or m.startswith("rosbags.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rosbags", None)
    r = run_cli(tmp_path / "x.bag", "--out", tmp_path / "ds")
    assert r.exit_code == 1 and "pip install 'rosbags>=0.11'" in r.output
