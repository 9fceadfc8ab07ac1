"""The paper's image preprocessing, written once for the converter, the trainer and the node.

Centre crop to a square (640x512 -> 512x512), then antialiased downsampling to
the model size (box filter, i.e. area averaging), then [0, 1] floats in CHW.
Pillow does the resampling; it works with NumPy 1.26 (ROS 2 Jazzy) and 2.x.
"""

from __future__ import annotations

import numpy as np
from PIL import Image

from vidpred_ros.errors import InputError


def center_crop_square(image: np.ndarray) -> np.ndarray:
    """(H, W, C) -> (S, S, C) with S = min(H, W), centred."""
    height, width = image.shape[:2]
    side = min(height, width)
    top, left = (height - side) // 2, (width - side) // 2
    return image[top:top + side, left:left + side]


def preprocess_image(image: np.ndarray, size: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (3, size, size) float32 in [0, 1]."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise InputError(f"image must be (H, W, 3) uint8 RGB, got shape {image.shape} dtype {image.dtype}")
    square = Image.fromarray(np.ascontiguousarray(center_crop_square(image)))
    if square.size[0] != size:
        square = square.resize((size, size), resample=Image.Resampling.BOX)
    return np.asarray(square, dtype=np.float32).transpose(2, 0, 1) / 255.0
