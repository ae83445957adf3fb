"""Write small ROS 1 and ROS 2 bags for the tests, with rosbags' own writers."""

from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types


def _header(frame="cam"):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                    frame_id=frame)


def cloud_msg(xyzi: np.ndarray):
    """(H, W, 4) float32 x y z intensity -> PointCloud2 (with 4 bytes of padding a point)."""
    h, w, _ = xyzi.shape
    pf = T["sensor_msgs/msg/PointField"]
    fields = [pf(name=n, offset=4 * k, datatype=7, count=1) for k, n in
              enumerate(("x", "y", "z", "intensity"))]
    rec = np.zeros((h, w, 5), np.float32)
    rec[..., :4] = xyzi
    data = rec.tobytes()
    return T["sensor_msgs/msg/PointCloud2"](
        header=_header(), height=h, width=w, fields=fields, is_bigendian=False,
        point_step=20, row_step=20 * w, data=np.frombuffer(data, np.uint8), is_dense=False)


def depth_msgs(depth_mm: np.ndarray, fx=10.0, fy=10.0, cx=3.5, cy=2.5):
    h, w = depth_mm.shape
    img = T["sensor_msgs/msg/Image"](header=_header(), height=h, width=w, encoding="16UC1",
                                     is_bigendian=0, step=2 * w,
                                     data=np.frombuffer(depth_mm.astype("<u2").tobytes(),
                                                        np.uint8))
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                               do_rectify=False)
    info = T["sensor_msgs/msg/CameraInfo"](
        header=_header(), height=h, width=w, distortion_model="plumb_bob",
        d=np.zeros(5), k=np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1.0]), r=np.eye(3).ravel(),
        p=np.zeros(12), binning_x=0, binning_y=0, roi=roi)
    return img, info


def write_bag(path: Path, version: int, messages: list[tuple[str, object]]):
    """messages: (topic, msg) in order; ROS 1 (.bag file) or ROS 2 (folder)."""
    if version == 1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        ser = TS.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        writer = Writer(path, version=8)
        ser = TS.serialize_cdr
    with writer:
        conns = {}
        for k, (topic, msg) in enumerate(messages):
            mt = msg.__msgtype__
            if topic not in conns:
                msgtype = mt if version == 2 else TS.types[mt].__msgtype__
                conns[topic] = writer.add_connection(topic, msgtype, typestore=TS)
            writer.write(conns[topic], 1000 + k, ser(msg, mt))
    return path
