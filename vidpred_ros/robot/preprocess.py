"""The paper's image preprocessing, written once for the converter, the trainer and the node.

Centre crop to a square (640x512 -> 512x512), then antialiased downsampling to
the model size by exact area averaging, then [0, 1] floats in CHW. OpenCV's
INTER_AREA does the averaging: it weighs partly covered pixels by the area
they cover and rounds to nearest, and reads a cropped view without copying it.
Pillow's BOX filter, used before, is not exact: at factor 2 it rounds x.25 up
(a third of the pixels one level high), at 480 -> 64 it is up to 10 levels off.
"""

from __future__ import annotations

import cv2
import numpy as np

from vidpred_ros.errors import InputError


def center_crop_square(image: np.ndarray) -> np.ndarray:
    """(H, W, C) -> (S, S, C) with S = min(H, W), centred."""
    side, left, top = _crop(image.shape[1], image.shape[0])
    return image[top:top + side, left:left + side]


def crop_and_resize(image: np.ndarray, size: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (size, size, 3) uint8: what shards store, losslessly after this step.

    ``image`` may be a view (rows with padding, channels reversed or repeated): nothing is copied at full size.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise InputError(f"image must be (H, W, 3) uint8 RGB, got shape {image.shape} dtype {image.dtype}")
    if min(image.shape[:2]) < size:
        raise InputError(f"a {image.shape[1]}x{image.shape[0]} image is smaller than the model's {size}x{size}: "
                         f"it would be upsampled, not what the model was trained on")
    square = center_crop_square(image)
    if square.shape[0] == size:
        return square.copy()
    return np.ascontiguousarray(_area_resize(square, size))


def _area_resize(square: np.ndarray, size: int) -> np.ndarray:
    """OpenCV needs each pixel's channels side by side; reversing or repeating channels commutes with resizing,
    so BGR and mono views are resized as they lie and rearranged at the small size."""
    channel_step, pixel_step = square.strides[2], square.strides[1]
    if channel_step == -1 and pixel_step == 3:  # BGR seen as RGB
        return _area_resize(square[:, :, ::-1], size)[:, :, ::-1]
    if channel_step == 0:  # one channel seen three times
        small = cv2.resize(square[:, :, 0], (size, size), interpolation=cv2.INTER_AREA)
        return np.repeat(small[:, :, None], 3, axis=2)
    if not (channel_step == 1 and pixel_step == 3):
        square = np.ascontiguousarray(square)
    return cv2.resize(square, (size, size), interpolation=cv2.INTER_AREA)


def camera_to_model_pixels(pixels: np.ndarray, width: int, height: int, size: int) -> np.ndarray:
    """(..., 2) pixels (u, v) of a width x height camera image to the model's size x size image.

    Pixel centres at integers: the crop shifts, the box resize scales about pixel edges.
    """
    side, left, top = _crop(width, height)
    return (np.asarray(pixels, dtype=float) - (left, top) + 0.5) * (size / side) - 0.5


def model_to_camera_pixels(pixels: np.ndarray, width: int, height: int, size: int) -> np.ndarray:
    """The inverse of ``camera_to_model_pixels``."""
    side, left, top = _crop(width, height)
    return (np.asarray(pixels, dtype=float) + 0.5) * (side / size) - 0.5 + (left, top)


def _crop(width: int, height: int) -> tuple[int, int, int]:
    """Side, left and top of the centred square crop of a width x height image."""
    side = min(width, height)
    return side, (width - side) // 2, (height - side) // 2


def to_model_input(images: np.ndarray) -> np.ndarray:
    """(..., S, S, 3) uint8 -> (..., 3, S, S) float32 in [0, 1], the models' input."""
    return np.moveaxis(np.asarray(images, dtype=np.float32) / 255.0, -1, -3)


def unit_to_uint8(values):
    """[0, 1] floats (a NumPy array or a torch tensor; outside values clipped) to 0-255 uint8 rounded to
    nearest: the inverse of ``to_model_input``'s scaling, for predicted frames and masks."""
    scaled = values.clip(0, 1) * 255 + 0.5
    return scaled.astype(np.uint8) if isinstance(scaled, np.ndarray) else scaled.byte()

