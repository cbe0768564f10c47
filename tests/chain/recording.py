"""A robot's recording for the end-to-end tests: frames of the generator written as a ROS 1 bag with rosbags
(colour ``rgb8``, depth aligned to colour ``16UC1`` in millimetres, ``camera_info`` per frame), as the RealSense ROS
wrapper records them."""
from __future__ import annotations

from pathlib import Path

import numpy as np

COLOR = "/camera/color/image_raw"
DEPTH = "/camera/aligned_depth_to_color/image_raw"
INFO = "/camera/color/camera_info"
DEPTH_INFO = "/camera/aligned_depth_to_color/camera_info"
T0 = 1_700_000_000 * 10**9


def synth_frames(n: int, seed: int = 5, camera: str = "d435"):
    """``n`` rendered frames (RGBDFrame) of the generator, camera ``camera``."""
    from tomatovision.synth.generator import make_frame

    return [make_frame(seed, k, camera, k + 1)[0] for k in range(n)]


def write_frames_bag(path: Path, frames, fps: float = 15.0) -> Path:
    """The frames as a ROS 1 bag (depth in mm, 16-bit; 0 = no reading)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types

    def header(stamp, seq, frame):
        return T["std_msgs/msg/Header"](seq=seq, stamp=T["builtin_interfaces/msg/Time"](
            sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id=frame)

    def image(stamp, k, frame, enc, arr):
        arr = np.ascontiguousarray(arr)
        return T["sensor_msgs/msg/Image"](header=header(stamp, k, frame), height=arr.shape[0], width=arr.shape[1],
                                          encoding=enc, is_bigendian=0, step=arr.strides[0],
                                          data=arr.view(np.uint8).reshape(-1))

    def info(stamp, k, frame, intr):
        fx, fy, cx, cy = intr.fx, intr.fy, intr.cx, intr.cy
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return T["sensor_msgs/msg/CameraInfo"](
            header=header(stamp, k, frame), height=intr.height, width=intr.width, distortion_model="plumb_bob",
            D=np.zeros(5), K=np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1.0]), R=np.eye(3).reshape(-1),
            P=np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1.0, 0]), binning_x=0, binning_y=0, roi=roi)

    msgs = []
    for k, fr in enumerate(frames):
        t = T0 + int(k * 1e9 / fps)
        mm = np.rint(fr.depth * 1000).clip(0, 65535).astype(np.uint16)
        msgs += [(t, COLOR, "sensor_msgs/msg/Image", image(t, k, "color", "rgb8", fr.rgb)),
                 (t, INFO, "sensor_msgs/msg/CameraInfo", info(t, k, "color", fr.intrinsics)),
                 (t + 2_000_000, DEPTH, "sensor_msgs/msg/Image", image(t + 2_000_000, k, "depth", "16UC1", mm)),
                 (t + 2_000_000, DEPTH_INFO, "sensor_msgs/msg/CameraInfo", info(t, k, "depth", fr.intrinsics))]
    msgs.sort(key=lambda m: m[0])
    with Writer(path) as writer:
        conns = {}
        for t, topic, typ, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=store)
            writer.write(conns[topic], t + 5_000_000, store.serialize_ros1(msg, typ))
    return path
