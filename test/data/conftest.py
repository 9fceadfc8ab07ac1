"""Small real rosbag2 files written with rosbags, for the converter tests."""

import io
import json
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from PIL import Image
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
START = 1_767_225_600 * 10**9


def header(ns: int, frame: str = "cam"):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id=frame)


def image_msg(rgb: np.ndarray, ns: int, encoding: str = "rgb8", pad: int = 0):
    """An Image of ``rgb`` in ``encoding`` with ``pad`` bytes of row padding."""
    order = {"rgb8": [0, 1, 2], "bgr8": [2, 1, 0], "rgba8": [0, 1, 2, 0], "bgra8": [2, 1, 0, 0], "mono8": [0]}
    if encoding in order:
        pixels = rgb[:, :, order[encoding]].copy()
        if encoding in ("rgba8", "bgra8"):
            pixels[:, :, 3] = 255
    else:  # rgb16 / mono16, little endian
        pixels = (rgb[:, :, [0, 1, 2] if encoding == "rgb16" else [0]].astype("<u2") * 257)
    height, width = rgb.shape[:2]
    rows = pixels.reshape(height, -1).view(np.uint8)
    step = rows.shape[1] + pad
    data = np.zeros((height, step), dtype=np.uint8)
    data[:, :rows.shape[1]] = rows
    return T["sensor_msgs/msg/Image"](header=header(ns), height=height, width=width, encoding=encoding,
                                      is_bigendian=0, step=step, data=data.reshape(-1))


def compressed_msg(rgb: np.ndarray, ns: int, fmt: str = "png"):
    buffer = io.BytesIO()
    Image.fromarray(rgb).save(buffer, format="PNG" if fmt == "png" else "JPEG", quality=95)
    return T["sensor_msgs/msg/CompressedImage"](header=header(ns), format=fmt,
                                                data=np.frombuffer(buffer.getvalue(), dtype=np.uint8))


def pose_msg(ns: int, x: float):
    return T["geometry_msgs/msg/PoseStamped"](
        header=header(ns, "base_link"),
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.1),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=1.0, y=0.0, z=0.0, w=0.0)))


def scene_image(t: float, size: tuple[int, int] = (40, 50)) -> np.ndarray:
    """A frame whose content encodes its time, so synchronisation can be checked from pixels."""
    image = np.zeros((*size, 3), dtype=np.uint8)
    image[..., 0] = int(round(t * 10)) % 256
    image[..., 1] = np.arange(size[1], dtype=np.uint8)[None, :] * 3
    image[..., 2] = 100
    return image


@pytest.fixture
def write_bag(tmp_path: Path) -> Callable[..., Path]:
    """Write a bag of pushes: camera at camera_hz (with jitter), state at 50 Hz, action at 10 Hz."""

    def write(name: str = "bag", pushes: int = 2, push_s: float = 2.0, camera_hz: float = 30.0,
              storage: str = "mcap", compress: bool = False, encoding: str = "rgb8", pad: int = 0,
              compressed: str | None = None, camera_gap: tuple[float, float] | None = None,
              events: bool = True, state_type: str = "geometry_msgs/msg/PoseStamped", bad_poses: bool = False,
              empty_images: bool = False, event_fields: dict | None = None, event_offset_s: float | None = None
              ) -> Path:
        path = tmp_path / name
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        if compress:
            writer.set_compression(CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE,
                                   CompressionFormat.ZSTD)
        rng = np.random.default_rng(0)
        with writer:
            cam_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
            cam = writer.add_connection("/camera/image_raw", cam_type, typestore=TS)
            state = writer.add_connection("/gripper/pose", state_type, typestore=TS)
            action = writer.add_connection("/gripper/commanded_pose", "geometry_msgs/msg/PoseStamped", typestore=TS)
            event = writer.add_connection("/push/event", "std_msgs/msg/String", typestore=TS)
            messages = []
            for push in range(pushes):
                t0 = push * (push_s + 1.5)
                for k in range(int(push_s * camera_hz) + 1):
                    t = t0 + k / camera_hz + rng.uniform(-0.003, 0.003)
                    if camera_gap and camera_gap[0] <= t - t0 <= camera_gap[1]:
                        continue
                    ns = START + round(t * 1e9)
                    rgb = scene_image(t)
                    msg = compressed_msg(rgb, ns, compressed) if compressed else image_msg(rgb, ns, encoding, pad)
                    messages.append((ns, cam, msg))
                for k in range(int(push_s * 50) + 1):
                    ns = START + round((t0 + k / 50) * 1e9)
                    msg = pose_msg(ns, t0 + k / 50) if state_type.endswith("PoseStamped") else \
                        T["std_msgs/msg/String"](data="x")
                    if bad_poses and push == 0 and k in (10, 11, 12):  # NaN, inf, a zero quaternion
                        msg.pose.position.x = [float("nan"), float("inf"), 0.5][k - 10]
                        if k == 12:
                            msg.pose.orientation.x = 0.0
                    messages.append((ns, state, msg))
                if empty_images and push == 0:
                    for k in (3, 4):
                        ns = START + round((t0 + k / 10 + 0.05) * 1e9)
                        empty = T["sensor_msgs/msg/Image"](header=header(ns), height=0, width=0, encoding="rgb8",
                                                           is_bigendian=0, step=0, data=np.zeros(0, np.uint8))
                        messages.append((ns, cam, empty))
                for k in range(int(push_s * 10) + 1):
                    ns = START + round((t0 + k / 10) * 1e9)
                    messages.append((ns, action, pose_msg(ns, t0 + k / 10 + 0.1)))
                if events:
                    for kind, t in (("start", t0), ("end", t0 + push_s)):
                        ns = START + round((t + (event_offset_s or 0.0)) * 1e9)
                        own = {} if event_offset_s is None else {"stamp_ns": ns}  # another node's clock
                        text = json.dumps({"event": kind, "push": push, "motion": "push",
                                           "objects": "seen", **own, **(event_fields or {})})
                        messages.append((ns, event, T["std_msgs/msg/String"](data=text)))
            for ns, connection, msg in sorted(messages, key=lambda m: m[0]):
                writer.write(connection, ns, TS.serialize_cdr(msg, connection.msgtype))
        return path

    return write
