"""rclpy messages from arrays, for every node of the package (the rosbags side lives in sim/record.py)."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import Image, JointState

from vidpred_ros.robot.messages import ns_to_stamp_fields


def set_header(msg, stamp_ns: int, frame_id: str) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns_to_stamp_fields(stamp_ns).values()
    msg.header.frame_id = frame_id


def image_message(rgb_or_mono: np.ndarray, stamp_ns: int, frame_id: str) -> Image:
    """(H, W, 3) rgb8 or (H, W) mono8 uint8 to an Image; data as bytes, ~1000x faster than an array."""
    msg = Image()
    set_header(msg, stamp_ns, frame_id)
    msg.height, msg.width = int(rgb_or_mono.shape[0]), int(rgb_or_mono.shape[1])
    msg.encoding, msg.step = ("mono8", msg.width) if rgb_or_mono.ndim == 2 else ("rgb8", msg.width * 3)
    msg.data = np.ascontiguousarray(rgb_or_mono, dtype=np.uint8).tobytes()
    return msg


def pose_message(position: np.ndarray, quaternion: np.ndarray, stamp_ns: int, frame_id: str) -> PoseStamped:
    """Position (3,) and quaternion x, y, z, w (4,) to a PoseStamped."""
    msg = PoseStamped()
    set_header(msg, stamp_ns, frame_id)
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = (float(v) for v in position)
    q.x, q.y, q.z, q.w = (float(v) for v in quaternion)
    return msg


def joint_message(names: tuple[str, ...], positions: np.ndarray, stamp_ns: int, frame_id: str) -> JointState:
    msg = JointState()
    set_header(msg, stamp_ns, frame_id)
    msg.name = list(names)
    msg.position = [float(v) for v in positions]
    return msg
