"""The converter's hot messages read in place from their CDR bytes: camera images and stamped poses.

Written by hand because rosbags' general deserialiser spends 50-70 microseconds building nested
message objects per message; a long bag holds one image and two or more poses per frame, and
that was a sixth of the conversion time. These readers take the same bytes rosbags does (the
4-byte encapsulation header, then XCDR1 with alignment counted from after it, little or big
endian) and are tested against rosbags' own serialiser.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from vidpred_ros.errors import InputError


@dataclass(frozen=True)
class ImageFields:
    """The fields of a sensor_msgs/msg/Image that ``messages.image_to_rgb`` reads; data is a view."""

    stamp_ns: int
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


class _Cursor:
    """Reads CDR fields in order from a message's bytes, aligning as the encoding requires."""

    def __init__(self, raw: bytes | memoryview):
        self.raw = memoryview(raw)
        if len(self.raw) < 4 or self.raw[0] != 0 or self.raw[1] not in (0, 1):
            raise InputError(f"not a CDR message: encapsulation header {bytes(self.raw[:4]).hex()!r}")
        self.order = "<" if self.raw[1] == 1 else ">"
        self.at = 4

    def read(self, kind: str, count: int = 1) -> tuple:
        size = struct.calcsize(kind)
        self.at = 4 + (self.at - 4 + size - 1) // size * size
        values = struct.unpack_from(f"{self.order}{count}{kind}", self.raw, self.at)
        self.at += size * count
        return values

    def string(self) -> str:
        (length,) = self.read("I")  # with its NUL
        text = bytes(self.raw[self.at:self.at + max(length - 1, 0)]).decode()
        self.at += length
        return text

    def stamp_ns(self) -> int:
        sec, nanosec = self.read("i")[0], self.read("I")[0]
        return sec * 1_000_000_000 + nanosec

    def header(self) -> int:
        """A std_msgs/Header: its stamp; the frame id is skipped."""
        stamp = self.stamp_ns()
        (length,) = self.read("I")
        self.at += length
        return stamp

    def header_with_frame(self) -> tuple[int, str]:
        """A std_msgs/Header: its stamp and frame id."""
        return self.stamp_ns(), self.string()

    def payload(self, what: str) -> memoryview:
        """A uint8[] sequence as a view of the message's bytes; InputError if fewer bytes are there."""
        (length,) = self.read("I")
        data = self.raw[self.at:self.at + length]
        if len(data) != length:
            raise InputError(f"{what} is truncated: {length} data bytes announced, {len(data)} present")
        return data


def header_stamp_ns(raw: bytes | memoryview) -> int:
    """The header stamp of a serialised message whose first field is a std_msgs/Header."""
    return _Cursor(raw).stamp_ns()


def image_fields(raw: bytes | memoryview) -> ImageFields:
    """A serialised sensor_msgs/msg/Image, its pixels a view of ``raw``."""
    try:
        cursor = _Cursor(raw)
        stamp = cursor.header()
        height, width = cursor.read("I", 2)
        encoding = cursor.string()
        (is_bigendian,) = cursor.read("B")
        (step,) = cursor.read("I")
        data = cursor.payload("image message")
    except (struct.error, UnicodeDecodeError) as error:
        raise InputError(f"image message is truncated or malformed: {error}") from None
    return ImageFields(stamp, height, width, encoding, is_bigendian, step, data)


def pose_stamped(raw: bytes | memoryview) -> tuple[int, np.ndarray, np.ndarray, str]:
    """A serialised geometry_msgs/msg/PoseStamped: (stamp ns, position (3,), quaternion x, y, z, w (4,),
    frame id)."""
    try:
        cursor = _Cursor(raw)
        stamp, frame = cursor.header_with_frame()
        values = np.array(cursor.read("d", 7), dtype=np.float64)
    except (struct.error, UnicodeDecodeError) as error:
        raise InputError(f"pose message is truncated or malformed: {error}") from None
    return stamp, values[:3], values[3:], frame


def compressed_image_fields(raw: bytes | memoryview) -> tuple[int, str, memoryview]:
    """A serialised sensor_msgs/msg/CompressedImage: (stamp ns, format, the encoded bytes as a view)."""
    try:
        cursor = _Cursor(raw)
        stamp = cursor.header()
        fmt = cursor.string()
        data = cursor.payload("compressed image message")
    except (struct.error, UnicodeDecodeError) as error:
        raise InputError(f"compressed image message is truncated or malformed: {error}") from None
    return stamp, fmt, data
