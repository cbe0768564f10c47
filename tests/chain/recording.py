"""A robot's recording for the end-to-end tests: frames of the generator written as a ROS 1 bag with rosbags
(colour ``rgb8``, depth aligned to colour ``16UC1`` in millimetres, ``camera_info`` per frame), as the RealSense ROS
wrapper records them."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.data.bag_messages import message_builders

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
    header, image, camera_info = message_builders(store)

    def info(stamp, k, frame, intr):
        return camera_info(stamp, k, frame, (intr.width, intr.height), intr.fx, intr.fy, intr.cx, intr.cy)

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
