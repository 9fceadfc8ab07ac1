"""Pictures of predictions: rows of frames side by side, written as an animated GIF.

Pillow writes the GIF (well kept, no video codec needed); only the tiling of
rows into one canvas per time step is ours.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from vidpred_ros.data.preprocess import unit_to_uint8
from vidpred_ros.fileio import atomic_write


def to_uint8(frames: np.ndarray) -> np.ndarray:
    """(..., C, H, W) floats in [0, 1] (C = 1 or 3) to (..., H, W, 3) uint8."""
    images = np.moveaxis(unit_to_uint8(np.asarray(frames, dtype=np.float32)), -3, -1)
    return np.repeat(images, 3, axis=-1) if images.shape[-1] == 1 else images


def tile_rows(rows: list[np.ndarray], scale: int = 2, gap: int = 2) -> np.ndarray:
    """Put R sequences of (T, H, W, 3) uint8 frames side by side: T canvases (T, H, R*(W+gap), 3)."""
    length = rows[0].shape[0]
    for index, row in enumerate(rows):
        if row.shape[0] != length:
            raise ValueError(f"row {index} has {row.shape[0]} frames, row 0 has {length}")
    padded = [np.pad(row, ((0, 0), (0, 0), (0, gap), (0, 0)), constant_values=255) for row in rows]
    canvas = np.concatenate(padded, axis=2)
    return canvas.repeat(scale, axis=1).repeat(scale, axis=2)


def write_gif(path: str | Path, frames: np.ndarray, fps: float = 5.0) -> None:
    """Write (T, H, W, 3) uint8 frames as a looping GIF, atomically."""
    images = [Image.fromarray(frame) for frame in frames]

    def write(tmp: Path) -> None:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(1000 / fps), loop=0)

    atomic_write(Path(path), write)
