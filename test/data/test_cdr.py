"""The in-place CDR readers against rosbags' serialiser: every frame-id length (alignment), both byte orders."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from vidpred_ros.data.cdr import header_stamp_ns, image_fields, pose_stamped
from vidpred_ros.errors import InputError
from vidpred_ros.robot.messages import image_to_rgb

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types


def _header(sec: int, nanosec: int, frame: str):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame)


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("frame", ["", "a", "ab", "abc", "camera", "base_link_7"])
def test_pose_stamped_reads_what_rosbags_wrote(frame: str, little_endian: bool) -> None:
    rng = np.random.default_rng(len(frame))
    position, quaternion = rng.normal(size=3), rng.normal(size=4)
    msg = T["geometry_msgs/msg/PoseStamped"](header=_header(1_767_225_600, 123_456_789, frame), pose=T[
        "geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=position[0], y=position[1], z=position[2]),
                                  orientation=T["geometry_msgs/msg/Quaternion"](*quaternion)))
    raw = TS.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped", little_endian=little_endian)
    stamp, got_position, got_quaternion, got_frame = pose_stamped(raw)
    assert stamp == 1_767_225_600_123_456_789 == header_stamp_ns(raw) and got_frame == frame
    assert np.array_equal(got_position, position) and np.array_equal(got_quaternion, quaternion)


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("frame, encoding, pad", [("", "rgb8", 0), ("cam", "bgr8", 3), ("camera_1", "mono8", 1),
                                                  ("c", "rgb16", 2)])
def test_image_fields_read_what_rosbags_wrote(frame: str, encoding: str, pad: int, little_endian: bool) -> None:
    channels, depth = {"rgb8": (3, 1), "bgr8": (3, 1), "mono8": (1, 1), "rgb16": (3, 2)}[encoding]
    height, width = 5, 7
    step = width * channels * depth + pad
    data = np.random.default_rng(pad).integers(0, 256, size=height * step, dtype=np.uint8)
    msg = T["sensor_msgs/msg/Image"](header=_header(-3, 7, frame), height=height, width=width, encoding=encoding,
                                     is_bigendian=1, step=step, data=data)
    raw = TS.serialize_cdr(msg, "sensor_msgs/msg/Image", little_endian=little_endian)
    fields = image_fields(raw)
    assert (fields.stamp_ns, fields.height, fields.width, fields.encoding, fields.is_bigendian, fields.step) == \
        (-3 * 10**9 + 7, height, width, encoding, 1, step)
    assert bytes(fields.data) == data.tobytes()
    assert np.array_equal(image_to_rgb(fields), image_to_rgb(TS.deserialize_cdr(raw, "sensor_msgs/msg/Image")))


def test_truncated_and_foreign_bytes_are_refused_by_name() -> None:
    msg = T["sensor_msgs/msg/Image"](header=_header(0, 0, "camera"), height=2, width=2, encoding="rgb8",
                                     is_bigendian=0, step=6, data=np.zeros(12, dtype=np.uint8))
    raw = TS.serialize_cdr(msg, "sensor_msgs/msg/Image")
    with pytest.raises(InputError, match="truncated: 12 data bytes announced, 5 present"):
        image_fields(raw[:-7])
    with pytest.raises(InputError, match="truncated or malformed"):
        image_fields(raw[:20])
    with pytest.raises(InputError, match="not a CDR message"):
        pose_stamped(b"\x07\x00\x00\x00" + bytes(60))
    with pytest.raises(InputError, match="pose message is truncated"):
        pose_stamped(raw[:30])
