"""`vidpred predict`: the paper's counterfactual figure as a GIF or MP4.

Ground truth, then the prediction under each action set, then the background
mask (what the model copies from the previous frame) and the strongest
transformed-image mask, side by side; a stochastic model's samples of each
action set side by side (``samples``). Action sets are relative to the last
commanded pose of the context, because the actions are absolute commanded
poses (``robot.vectors.counterfactual``): ``zero`` holds it, ``scale:1.5`` moves
1.5 times as far as recorded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from vidpred_ros.errors import InputError
from vidpred_ros.fileio import atomic_write
from vidpred_ros.model.network import Prediction, Predictor
from vidpred_ros.options import check, option
from vidpred_ros.pictures.gif import tile_rows, to_uint8, write_gif
from vidpred_ros.robot.preprocess import to_model_input
from vidpred_ros.robot.vectors import counterfactual, counterfactual_origin

#: The paper's counterfactual figure: the recorded actions, no motion, and 1.5 times the motion.
COUNTERFACTUALS = ("recorded", "zero", "scale:1.5")


@dataclass(frozen=True)
class PredictOptions:
    actions: tuple[str, ...] = option(COUNTERFACTUALS, "comma-separated action sets: recorded, zero, scale:F")
    horizon: int = option(10, "predicted steps", low=1)
    episode: int = option(0, "which episode of the shards (or push of the bag)", low=0)
    samples: int = option(1, "futures per action set side by side (a stochastic model's latent drawn from the "
                             "prior for each; a deterministic model has one)", low=1, high=16)
    seed: int = option(0, "the seed of those draws", low=0)

    def __post_init__(self) -> None:
        check(self)


def column_label(action_set: str) -> str:
    """What a prediction column shows, in words."""
    if action_set == "recorded":
        return "predicted: recorded actions"
    if action_set == "zero":
        return "predicted: holding still"
    return f"predicted: {action_set.split(':', 1)[1]}x the motion"


@dataclass
class Picture:
    rows: list[np.ndarray]     # (T, S, S, 3) uint8 each, side by side in the picture
    labels: list[str]          # one per row
    prediction: Prediction
    context: np.ndarray        # (K, S, S, 3) uint8: the frames the model was given

    def frames(self) -> tuple[list[np.ndarray], list[str]]:
        """The columns with the context first (in every column: what each prediction starts from; masks
        grey), and a caption per frame."""
        context_frames, horizon = len(self.context), len(self.rows[0])
        grey = np.full_like(self.context, 128)
        rows = [np.concatenate([grey if "mask" in label else self.context, row])
                for row, label in zip(self.rows, self.labels, strict=True)]
        captions = [f"context frame {i + 1} of {context_frames}: the model's input" for i in range(context_frames)]
        captions += [f"predicted step {t + 1} of {horizon}" for t in range(horizon)]
        return rows, captions


def predict_sequences(model: Predictor, images: np.ndarray, states: np.ndarray, actions: np.ndarray,
                      action_sets: tuple[str, ...], horizon: int, samples: int = 1, seed: int = 0) -> Picture:
    """The picture's rows and their labels, and the prediction, from one episode of (T, S, S, 3) uint8 images;
    ``samples`` futures of each action set (``Prediction.samples`` says how many the model gave)."""
    context_frames = model.config.context_frames
    if len(images) < context_frames + horizon:
        raise InputError(f"the episode has {len(images)} frames, fewer than context {context_frames} + horizon "
                         f"{horizon}")
    frames = to_model_input(images[:context_frames + horizon])
    recorded = actions[context_frames - 1:context_frames - 1 + horizon]
    origin = counterfactual_origin(states, actions, context_frames)
    candidates = np.stack([counterfactual(kind, recorded, origin) for kind in action_sets])
    prediction = model.rollout(torch.from_numpy(frames[:context_frames]),
                               torch.from_numpy(states[:context_frames].astype(np.float32)),
                               torch.from_numpy(actions[:context_frames - 1].astype(np.float32)),
                               torch.from_numpy(candidates.astype(np.float32)), samples=samples,
                               generator=torch.Generator().manual_seed(seed)).finite()
    drawn = prediction.samples
    rows = [to_uint8(frames[context_frames:])] + [to_uint8(prediction.frames[i].clamp(0, 1).numpy())
                                                  for i in range(len(action_sets) * drawn)]
    labels = ["ground truth", *(column_label(kind) + (f", sample {n + 1}" if drawn > 1 else "")
                                for kind in action_sets for n in range(drawn))]
    if prediction.masks is not None:
        masks = prediction.masks[0].numpy()
        rows.append(to_uint8(masks[:, :1]))
        labels.append("background mask")
        if masks.shape[1] > 1:
            rows.append(to_uint8(masks[:, 1:].max(axis=1, keepdims=True)))
            labels.append("top mask")
    return Picture(rows, labels, prediction, to_uint8(frames[:context_frames]))


def write_video(path: Path, picture: Picture, fps: float = 5.0) -> None:
    """The picture, labelled, as a GIF or MP4 (context frames first)."""
    rows, captions = picture.frames()
    canvas = tile_rows(rows, scale=3, labels=picture.labels, captions=captions)
    if path.suffix.lower() == ".gif":
        write_gif(path, canvas, fps=fps)
    elif path.suffix.lower() == ".mp4":
        import imageio.v2 as imageio

        def write(tmp: Path) -> None:
            # The ffmpeg binary ships inside the imageio-ffmpeg wheel.
            with imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1) as video:
                for frame in canvas:
                    video.append_data(frame)

        atomic_write(path, write)
    else:
        raise InputError(f"--out must end in .gif or .mp4, got {path}")
