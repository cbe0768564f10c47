"""ROS message builders for the bags the tests write with rosbags (``dataset import bag``, the chain test)."""
from __future__ import annotations

import numpy as np


def message_builders(store, ros2: bool = False):
    """(header, image, camera_info) builders on a rosbags typestore: ``header(stamp_ns, seq, frame)``,
    ``image(stamp_ns, seq, frame, encoding, array)``, ``camera_info(stamp_ns, seq, frame, (w, h), fx, fy, cx, cy)``
    (plumb_bob, no distortion); ROS 2 headers carry no seq and name the matrices in lower case."""
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def header(stamp: int, seq: int, frame: str):
        t = Time(sec=stamp // 10**9, nanosec=stamp % 10**9)
        return Header(stamp=t, frame_id=frame) if ros2 else Header(seq=seq, stamp=t, frame_id=frame)

    def image(stamp, k, frame, enc, arr):
        arr = np.ascontiguousarray(arr)
        return T["sensor_msgs/msg/Image"](header=header(stamp, k, frame), height=arr.shape[0], width=arr.shape[1],
                                          encoding=enc, is_bigendian=0, step=arr.strides[0],
                                          data=arr.view(np.uint8).reshape(-1))

    def camera_info(stamp, k, frame, size, fx, fy, cx, cy):
        K = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1.0])
        P = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1.0, 0])
        names = ("d", "k", "r", "p") if ros2 else ("D", "K", "R", "P")
        kw = dict(zip(names, (np.zeros(5), K, np.eye(3).reshape(-1), P)))
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return T["sensor_msgs/msg/CameraInfo"](header=header(stamp, k, frame), height=size[1], width=size[0],
                                               distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi, **kw)

    return header, image, camera_info
