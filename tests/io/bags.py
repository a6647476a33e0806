"""Writing small ROS 1 and ROS 2 bags with ``rosbags``, as a vehicle's recorder would."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

ODOM = "nav_msgs/msg/Odometry"
FIX = "sensor_msgs/msg/NavSatFix"
POSE = "geometry_msgs/msg/PoseStamped"
POSECOV = "geometry_msgs/msg/PoseWithCovarianceStamped"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"


def _store(ros: int):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)


def _header(store, stamp_ns: int, seq: int = 0):
    types = store.types
    stamp = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9,
                                                 nanosec=stamp_ns % 10**9)
    fields = types["std_msgs/msg/Header"].__dataclass_fields__
    extra = {"seq": seq} if "seq" in fields else {}
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id="base", **extra)


def quaternion(heading_deg: float):
    """(x, y, z, w) of a compass heading: ENU yaw = 90 - heading, about the up axis."""
    yaw = math.radians(90.0 - heading_deg)
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def image_msg(store, stamp_ns, frame, *, encoding=None, data=None, fmt="jpeg", seq=0):
    """A CompressedImage of ``data`` (encoded bytes), or an Image of ``frame`` in ``encoding``."""
    types = store.types
    header = _header(store, stamp_ns, seq)
    if data is not None:
        return types[COMPRESSED](header=header, format=fmt,
                                 data=np.frombuffer(bytes(data), np.uint8))
    if encoding == "rgb8":
        pixels = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    elif encoding == "mono16":
        pixels = frame.astype(np.uint16) * 257
    else:
        pixels = frame
    h, w = frame.shape[:2]
    step = pixels.strides[0]
    return types[IMAGE](header=header, height=h, width=w, encoding=encoding, is_bigendian=0,
                        step=step, data=np.ascontiguousarray(pixels).view(np.uint8).reshape(-1))


def nav_msg(store, kind, stamp_ns, *, x=0.0, y=0.0, heading=None, lat=0.0, lon=0.0, seq=0):
    types = store.types
    header = _header(store, stamp_ns, seq)
    if kind == FIX:
        status = types["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
        return types[FIX](header=header, status=status, latitude=lat, longitude=lon,
                          altitude=-20.0, position_covariance=np.zeros(9),
                          position_covariance_type=0)
    q = (0.0, 0.0, 0.0, 0.0) if heading is None else quaternion(heading)
    pose = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=x, y=y, z=-20.0),
        orientation=types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
    if kind == POSE:
        return types[POSE](header=header, pose=pose)
    cov = np.zeros(36)
    if kind == POSECOV:
        return types[POSECOV](header=header, pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose, covariance=cov))
    twist = types["geometry_msgs/msg/Twist"](
        linear=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0))
    return types[ODOM](
        header=header, child_frame_id="base_link",
        pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov))


def write_bag(path: Path, ros: int, messages: list[tuple[str, str, int, dict]], *,
              storage: str = "sqlite3") -> Path:
    """Write ``(topic, msgtype, stamp_ns, fields)`` messages, each recorded at its stamp.

    ``fields`` go to :func:`image_msg` (image types) or :func:`nav_msg`. ROS 1 writes a
    ``.bag`` file; ROS 2 a bag folder (``sqlite3`` or ``mcap`` storage).
    """
    store = _store(ros)
    if ros == 1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        serialize = store.serialize_cdr
    with writer:
        connections = {}
        for seq, (topic, msgtype, stamp, fields) in enumerate(messages):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            if msgtype in (IMAGE, COMPRESSED):
                msg = image_msg(store, stamp, seq=seq, **fields)
            else:
                msg = nav_msg(store, msgtype, stamp, seq=seq, **fields)
            writer.write(connections[topic], stamp, serialize(msg, msgtype))
    return path
