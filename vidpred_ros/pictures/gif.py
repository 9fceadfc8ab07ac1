"""Pictures of predictions: rows of frames side by side, labelled, written as an animated GIF.

Pillow writes the GIF and draws the text (its default font, no font file to
ship); only the tiling of rows into one canvas per time step is ours. A GIF
holds 256 colours a frame: small marks (a goal cross, a label) would be merged
into their surroundings' colours by an adaptive palette, so the palette keeps
``MARK_COLOURS`` exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from vidpred_ros.fileio import atomic_write
from vidpred_ros.robot.preprocess import unit_to_uint8

TEXT, PAPER = (0, 0, 0), (255, 255, 255)
RED, GREEN = (255, 40, 40), (40, 230, 40)
#: Colours a GIF frame's palette always holds exactly: text, background and the markers drawn on frames.
MARK_COLOURS = (TEXT, PAPER, RED, GREEN)
LABEL_HEIGHT = 16


def to_uint8(frames: np.ndarray) -> np.ndarray:
    """(..., C, H, W) floats in [0, 1] (C = 1 or 3) to (..., H, W, 3) uint8."""
    images = np.moveaxis(unit_to_uint8(np.asarray(frames, dtype=np.float32)), -3, -1)
    return np.repeat(images, 3, axis=-1) if images.shape[-1] == 1 else images


def _font() -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=12)  # Pillow >= 10.1 with FreeType: a scalable font
    except TypeError:
        return ImageFont.load_default()


def _text_strip(width: int, texts: list[tuple[int, str]]) -> np.ndarray:
    """A white strip LABEL_HEIGHT high with each text starting at its x."""
    strip = Image.new("RGB", (width, LABEL_HEIGHT), PAPER)
    draw, font = ImageDraw.Draw(strip), _font()
    for x, text in texts:
        draw.text((x + 3, 1), text, fill=TEXT, font=font)
    return np.asarray(strip)


def tile_rows(rows: list[np.ndarray], scale: int = 2, gap: int = 2, labels: list[str] | None = None,
              captions: list[str] | None = None) -> np.ndarray:
    """Put R sequences of (T, H, W, 3) uint8 frames side by side: T canvases (T, H', R*(W+gap), 3).

    ``labels`` names each column above it; ``captions`` (one per time step) says under the frames what
    the step is (a context frame, predicted step t of T).
    """
    length = rows[0].shape[0]
    for index, row in enumerate(rows):
        if row.shape[0] != length:
            raise ValueError(f"row {index} has {row.shape[0]} frames, row 0 has {length}")
    if labels is not None and len(labels) != len(rows):
        raise ValueError(f"{len(labels)} labels for {len(rows)} columns")
    if captions is not None and len(captions) != length:
        raise ValueError(f"{len(captions)} captions for {length} frames")
    padded = [np.pad(row, ((0, 0), (0, 0), (0, gap), (0, 0)), constant_values=255) for row in rows]
    canvas = np.concatenate(padded, axis=2).repeat(scale, axis=1).repeat(scale, axis=2)
    column = (rows[0].shape[2] + gap) * scale
    if labels is not None:
        header = _text_strip(canvas.shape[2], [(i * column, label) for i, label in enumerate(labels)])
        canvas = np.concatenate([np.broadcast_to(header, (length, *header.shape)), canvas], axis=1)
    if captions is not None:
        footers = np.stack([_text_strip(canvas.shape[2], [(0, caption)]) for caption in captions])
        canvas = np.concatenate([canvas, footers], axis=1)
    return np.ascontiguousarray(canvas)


def paletted(frame: np.ndarray) -> Image.Image:
    """A frame in 256 colours: an adaptive palette of the rest, and ``MARK_COLOURS`` exactly."""
    image = Image.fromarray(frame)
    adaptive = image.quantize(colors=256 - len(MARK_COLOURS), method=Image.Quantize.MEDIANCUT)
    palette = adaptive.getpalette()[:3 * (256 - len(MARK_COLOURS))]
    palette += [0] * (3 * (256 - len(MARK_COLOURS)) - len(palette)) + [c for colour in MARK_COLOURS for c in colour]
    target = Image.new("P", (1, 1))
    target.putpalette(palette)
    return image.quantize(palette=target, dither=Image.Dither.NONE)


def write_gif(path: str | Path, frames: np.ndarray, fps: float = 5.0) -> None:
    """Write (T, H, W, 3) uint8 frames as a looping GIF, atomically."""
    images = [paletted(frame) for frame in frames]

    def write(tmp: Path) -> None:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(1000 / fps), loop=0)

    atomic_write(Path(path), write)
