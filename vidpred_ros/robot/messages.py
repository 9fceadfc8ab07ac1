"""The ROS-free message layer shared by the simulator, the converter and the node.

sensor_msgs Image / CompressedImage to and from RGB uint8 arrays, stamps and
poses. Works on any object with the messages' field names (rosbags' classes and
rclpy's). Row padding (``step``) and byte order (``is_bigendian``) are honoured;
16-bit images are scaled to 8 bits. OpenCV decodes jpeg/png (faster than Pillow,
the same pixels).
Written by hand because cv_bridge's Python byteswap breaks on NumPy 2 and
rosbags-image ignores ``step`` (docs/ros.md).
"""

from __future__ import annotations

import cv2
import numpy as np

from vidpred_ros.errors import InputError

#: encoding -> (channels, bytes per channel, stored blue first)
ENCODINGS: dict[str, tuple[int, int, bool]] = {
    "rgb8": (3, 1, False), "bgr8": (3, 1, True), "rgba8": (4, 1, False), "bgra8": (4, 1, True),
    "mono8": (1, 1, False), "8UC1": (1, 1, False), "8UC3": (3, 1, False),
    "rgb16": (3, 2, False), "bgr16": (3, 2, True), "rgba16": (4, 2, False), "bgra16": (4, 2, True),
    "mono16": (1, 2, False), "16UC1": (1, 2, False),
}


def _to_uint8(values: np.ndarray) -> np.ndarray:
    if values.dtype == np.uint8:
        return values
    return np.round(values.astype(np.float32) / 257.0).astype(np.uint8)


def image_to_rgb(msg) -> np.ndarray:
    """A sensor_msgs/msg/Image to (H, W, 3) uint8 RGB.

    8-bit images come back as read-only views of the message's data (rows may be padded, channels reversed or
    repeated): a 640x480 image is never copied at full size on its way to ``crop_and_resize``.
    """
    encoding = msg.encoding
    if encoding not in ENCODINGS:
        raise InputError(f"image encoding {encoding!r} is not supported; supported: {sorted(ENCODINGS)}")
    channels, depth, blue_first = ENCODINGS[encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise InputError(f"image is {width}x{height}: an image needs pixels")
    row_bytes = width * channels * depth
    data = np.frombuffer(msg.data, dtype=np.uint8)  # a view of rosbags' arrays, rclpy's array('B') or bytes
    if step < row_bytes or data.size < step * height:
        raise InputError(f"image data of {data.size} bytes does not fit height={height}, width={width}, "
                         f"step={step}, encoding={encoding!r}")
    rows = data[:step * height].reshape(height, step)[:, :row_bytes]
    if depth == 1:
        pixels = rows.reshape(height, width, channels)
    else:
        dtype = np.dtype(">u2" if msg.is_bigendian else "<u2")
        pixels = _to_uint8(np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels))
    if channels == 1:
        return np.broadcast_to(pixels, (height, width, 3))
    return pixels[:, :, 2::-1] if blue_first else pixels[:, :, :3]


def decode_rgb(data, what: str) -> np.ndarray:
    """JPEG or PNG bytes (8 or 16 bits, gray, colour or with alpha) to RGB uint8, a view where the decoded
    image has its channels in another order (as ``image_to_rgb``); ``what`` names the bytes in errors."""
    decoded = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if decoded is None or decoded.size == 0:
        raise InputError(f"{what} of {len(data)} bytes cannot be decoded")
    pixels = _to_uint8(decoded)
    if pixels.ndim == 2:
        return np.broadcast_to(pixels[:, :, None], (*pixels.shape, 3))
    if pixels.shape[2] == 4:
        return cv2.cvtColor(pixels, cv2.COLOR_BGRA2RGB)
    return pixels[:, :, ::-1]  # OpenCV decodes to BGR; a view, as crop_and_resize takes it


def compressed_to_rgb(msg) -> np.ndarray:
    """A sensor_msgs/msg/CompressedImage (jpeg or png) to RGB uint8 (``decode_rgb``)."""
    kind = msg.format.lower()
    if "jpeg" not in kind and "jpg" not in kind and "png" not in kind:
        raise InputError(f"compressed image format {msg.format!r} is not supported (jpeg, png)")
    return decode_rgb(msg.data, f"compressed image ({msg.format!r})")


def message_to_rgb(msg, msgtype: str) -> np.ndarray:
    if msgtype == "sensor_msgs/msg/CompressedImage":
        return compressed_to_rgb(msg)
    return image_to_rgb(msg)


def rgb_to_image_fields(image: np.ndarray) -> dict:
    """Fields of a sensor_msgs/msg/Image holding (H, W, 3) uint8 RGB (data as one bytes copy)."""
    height, width, _ = image.shape
    return {"height": height, "width": width, "encoding": "rgb8", "is_bigendian": 0, "step": width * 3,
            "data": np.ascontiguousarray(image, dtype=np.uint8).reshape(-1)}


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time to integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp_fields(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def pose_to_arrays(msg) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs PoseStamped (or Pose) to (position (3,), quaternion x, y, z, w (4,))."""
    pose = getattr(msg, "pose", msg)
    p, q = pose.position, pose.orientation
    return np.array([p.x, p.y, p.z], dtype=np.float64), np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def tf_transforms(msg) -> list[tuple[str, str, int, np.ndarray, np.ndarray]]:
    """A tf2_msgs/TFMessage as (parent, child, stamp_ns, translation (3,), rotation x, y, z, w (4,)) per transform."""
    out = []
    for t in msg.transforms:
        tr, rot = t.transform.translation, t.transform.rotation
        out.append((t.header.frame_id.lstrip("/"), t.child_frame_id.lstrip("/"), stamp_to_ns(t.header.stamp),
                    np.array([tr.x, tr.y, tr.z], dtype=np.float64), np.array([rot.x, rot.y, rot.z, rot.w], np.float64)))
    return out


def joint_positions(msg, names: tuple[str, ...]) -> np.ndarray:
    """The positions of the named joints of a sensor_msgs/JointState, in the order of ``names``."""
    index = {name: i for i, name in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing:
        raise InputError(f"joint state lacks joint(s) {missing}; it has {list(msg.name)}")
    positions = np.asarray(msg.position, dtype=np.float64)
    if positions.size != len(msg.name):
        raise InputError(f"joint state has {len(msg.name)} names but {positions.size} positions")
    return positions[[index[n] for n in names]]
