"""`vidpred calibrate-int8`: a checkpoint's int8 calibration, from recorded pushes, checked on held-out ones.

The ranges come from the model predicting recorded pushes as it does at test time (free-running from
the recorded actions), so they cover the activations a rollout meets; they are written into the
checkpoint's header (``checkpoint.INT8_KEY``), the weights untouched. With ``--test``, the int8 model's
per-step PSNR is measured beside the fp32 one's on other pushes (docs/metrics.md's protocol).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model, save_checkpoint
from vidpred_ros.model.device import native_int8
from vidpred_ros.model.int8 import calibrate, quantize
from vidpred_ros.model.network import Predictor
from vidpred_ros.options import check, option
from vidpred_ros.train.evaluate import ONE_WINDOW_PER_EPISODE, batches
from vidpred_ros.train.metrics import psnr


@dataclass(frozen=True)
class CalibrationOptions:
    windows: int = option(64, "recorded windows the ranges are taken over (spread over the episodes)", low=1)
    horizon: int = option(10, "predicted steps per window, for calibration and the held-out check", low=1)
    batch_size: int = option(16, "windows per forward pass", low=1)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class CalibrationReport:
    checkpoint: str
    written: str
    layers: int                     # convolutions that run in int8
    windows: int                    # calibration windows
    test_sequences: int = 0         # held-out windows (first of each episode); 0 without --test
    psnr_fp32: tuple[float, ...] = ()        # per step, against the recorded frames
    psnr_int8: tuple[float, ...] = ()
    psnr_int8_vs_fp32: tuple[float, ...] = ()  # the int8 frames against the fp32 ones
    largest_drop_db: float | None = None     # max over steps of psnr_fp32 - psnr_int8
    native_int8: bool = False                # whether this CPU has VNNI or AMX (the check runs either way)


def _windows(root: Path, length: int, count: int) -> ShardDataset:
    dataset = ShardDataset(root, length, "all")
    if len(dataset) == 0:
        raise InputError(f"{root}: no episode of at least {length} frames to calibrate on")
    picked = np.linspace(0, len(dataset) - 1, min(count, len(dataset))).round().astype(int)
    dataset.windows = dataset.windows[np.unique(picked)]
    return dataset


def _predicted(model: Predictor, dataset: ShardDataset, batch_size: int, context: int) -> tuple[list, list]:
    predictions, truths = [], []
    for batch in batches(dataset, batch_size):
        predicted = model(batch["frames"], batch["states"], batch["actions"]).finite().frames
        predictions.append(predicted[:, context - 1:].float().clamp(0, 1))
        truths.append(batch["frames"][:, context:])
    return predictions, truths


def _per_step(pairs: zip) -> tuple[float, ...]:
    return tuple(torch.cat([psnr(a, b) for a, b in pairs]).mean(0).tolist())


def calibrate_checkpoint(checkpoint: Path, data: Path, out: Path | None = None, test: Path | None = None,
                         options: CalibrationOptions = CalibrationOptions()) -> CalibrationReport:
    """Calibrate ``checkpoint`` on ``data``'s pushes and write it (to ``out``, else in place, atomically)."""
    model = load_model(checkpoint)
    context = model.config.context_frames
    length = context + options.horizon
    dataset = _windows(data, length, options.windows)
    ranges = calibrate(model, lambda m: _predicted(m, dataset, options.batch_size, context))
    model.int8_ranges = ranges
    written = out or checkpoint
    save_checkpoint(written, model)
    report = CalibrationReport(str(checkpoint), str(written), len(ranges), len(dataset),
                               native_int8=native_int8(torch.device("cpu")))
    if test is None:
        return report
    held_out = ShardDataset(test, length, "all", stride=ONE_WINDOW_PER_EPISODE)
    if len(held_out) == 0:
        raise InputError(f"--test {test}: no episode of at least {length} frames")
    exact, truths = _predicted(model, held_out, options.batch_size, context)
    coarse, _ = _predicted(quantize(model, ranges), held_out, options.batch_size, context)
    fp32, int8 = _per_step(zip(exact, truths, strict=True)), _per_step(zip(coarse, truths, strict=True))
    return CalibrationReport(
        report.checkpoint, report.written, report.layers, report.windows, len(held_out), fp32, int8,
        _per_step(zip(coarse, exact, strict=True)), max(a - b for a, b in zip(fp32, int8, strict=True)),
        report.native_int8)
