"""Image and CompressedImage conversion with rosbags' message classes: encodings, padding, byte order."""

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from vidpred_ros.errors import InputError
from vidpred_ros.robot.messages import compressed_to_rgb, image_to_rgb, rgb_to_image_fields

T = get_typestore(Stores.ROS2_JAZZY).types
RGB = np.random.default_rng(0).integers(0, 256, size=(5, 7, 3), dtype=np.uint8)


def make(pixels: np.ndarray, encoding: str, pad: int = 0, big: bool = False):
    height, width = pixels.shape[:2]
    if pixels.dtype != np.uint8:
        pixels = pixels.astype(">u2" if big else "<u2")
    rows = np.ascontiguousarray(pixels).reshape(height, -1).view(np.uint8)
    data = np.zeros((height, rows.shape[1] + pad), dtype=np.uint8)
    data[:, :rows.shape[1]] = rows
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="c")
    return T["sensor_msgs/msg/Image"](header=header, height=height, width=width, encoding=encoding,
                                      is_bigendian=int(big), step=data.shape[1], data=data.reshape(-1))


@pytest.mark.parametrize("pad", [0, 3])
@pytest.mark.parametrize("encoding,pixels,expected", [
    ("rgb8", RGB, RGB),
    ("bgr8", RGB[:, :, ::-1], RGB),
    ("rgba8", np.dstack([RGB, np.full((5, 7), 9, np.uint8)]), RGB),
    ("bgra8", np.dstack([RGB[:, :, ::-1], np.full((5, 7), 9, np.uint8)]), RGB),
    ("mono8", RGB[:, :, :1], np.repeat(RGB[:, :, :1], 3, axis=2)),
])
def test_8_bit_encodings_with_row_padding(encoding, pixels, expected, pad) -> None:
    assert np.array_equal(image_to_rgb(make(pixels, encoding, pad)), expected)


@pytest.mark.parametrize("big", [False, True])
def test_16_bit_images_honour_byte_order(big: bool) -> None:
    wide = RGB.astype(np.uint16) * 257
    assert np.array_equal(image_to_rgb(make(wide, "rgb16", pad=2, big=big)), RGB)
    assert np.array_equal(image_to_rgb(make(wide[:, :, ::-1], "bgr16", big=big)), RGB)
    mono = image_to_rgb(make(wide[:, :, :1], "mono16", big=big))
    assert np.array_equal(mono[:, :, 0], RGB[:, :, 0])


def test_round_trip_through_fields() -> None:
    msg = T["sensor_msgs/msg/Image"](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""), **rgb_to_image_fields(RGB))
    assert np.array_equal(image_to_rgb(msg), RGB)


def test_bad_images_are_named() -> None:
    with pytest.raises(InputError, match="encoding 'yuv422' is not supported"):
        image_to_rgb(make(RGB, "yuv422"))
    short = make(RGB, "rgb8")
    short.data = short.data[:-5]
    with pytest.raises(InputError, match="does not fit height=5, width=7, step=21"):
        image_to_rgb(short)


@pytest.mark.parametrize("fmt", ["png", "jpeg"])
def test_compressed_images(fmt: str) -> None:
    import io

    from PIL import Image
    smooth = np.dstack([*np.meshgrid(np.arange(7) * 30, np.arange(5) * 40), np.full((5, 7), 90)]).astype(np.uint8)
    image = RGB if fmt == "png" else smooth  # jpeg is lossy: compare a smooth picture
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG" if fmt == "png" else "JPEG", quality=100)
    msg = T["sensor_msgs/msg/CompressedImage"](header=make(RGB, "rgb8").header, format=fmt,
                                               data=np.frombuffer(buffer.getvalue(), dtype=np.uint8))
    out = compressed_to_rgb(msg)
    if fmt == "png":
        assert np.array_equal(out, RGB)
    else:
        assert out.shape == image.shape and np.abs(out.astype(int) - image).mean() < 8
    msg.format = "tiff"
    with pytest.raises(InputError, match="'tiff' is not supported"):
        compressed_to_rgb(msg)
    msg.format, msg.data = "png", np.zeros(10, dtype=np.uint8)
    with pytest.raises(InputError, match="cannot be decoded"):
        compressed_to_rgb(msg)
