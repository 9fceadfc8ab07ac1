"""Training run configuration: a YAML file (or a shipped one by name) plus key=value overrides.

Defaults are the paper's (docs/paper.md): Adam 1e-3, batch 32, sequences
of 10 frames with 2 of context, scheduled sampling k = 900, l2 image loss plus
1e-4 times the state loss, 100k iterations, 95/5 split.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from vidpred_ros import assets
from vidpred_ros.errors import InputError
from vidpred_ros.options import option


@dataclass(frozen=True)
class TrainConfig:
    """A training run's settings; the help of each is listed by `vidpred train --help` (key=value)."""

    model: str = option("cdna", "model name (cdna, dna, stp, raw, diff, with suffixes: docs/paper.md)")
    preset: str = option("paper", "layer widths: paper or small")
    data: str = option("", "shard folder (--data)")
    out: str = option("runs/cdna", "run folder (--out)")
    iterations: int = option(100_000, "optimiser steps")
    batch_size: int = option(32, "sequences per step")
    lr: float = option(1e-3, "Adam's learning rate")
    sequence_length: int = option(10, "frames per training sequence")
    context_frames: int = option(2, "of which ground-truth context")
    schedule_k: float = option(900.0, "scheduled sampling's k; <= 0 feeds ground truth always")
    state_loss_weight: float = option(1e-4, "weight of the state loss beside the image loss")
    val_fraction: float = option(0.05, "share of the episodes held out for validation (at least one)")
    val_every: int = option(500, "steps between validations")
    val_batches: int = option(8, "batches per validation")
    checkpoint_every: int = option(500, "steps between checkpoints")
    log_every: int = option(20, "steps between TensorBoard scalars")
    image_every: int = option(2000, "steps between predicted sequences in TensorBoard")
    seed: int = option(0, "seed of the weights, the split and the sampling")
    device: str = option("auto", "torch device; auto: cuda if available, else cpu")
    bf16: bool = option(True, "bf16 autocast on CUDA and on CPUs with native bf16 (AMX, AVX-512 BF16)")
    in_memory: bool = option(True, "hold the shards on the device")
    workers: int = option(0, "threads reading batches ahead from disk (a slow disk, a GPU); on a CPU they "
                             "compete")
    threads: int = option(0, "torch CPU threads; 0 leaves PyTorch's default")
    init: str = option("", "start from this checkpoint's weights (fine-tuning; the layers that read another "
                           "vector layout start fresh)")

    @classmethod
    def load(cls, path: str | Path | None, overrides: list[str] = ()) -> "TrainConfig":
        """``path`` is a YAML file or the name of a shipped one (``config/train/``)."""
        values: dict[str, Any] = {}
        if path is not None:
            path = assets.config_file("train", path)
            loaded = yaml.safe_load(path.read_text()) or {}
            if not isinstance(loaded, dict):
                raise InputError(f"training config {path} must be a mapping, got {type(loaded).__name__}")
            values.update(loaded)
        for item in overrides:
            if "=" not in item:
                raise InputError(f"override {item!r} must look like key=value")
            key, text = item.split("=", 1)
            values[key] = yaml.safe_load(text)
        return cls.from_dict(values)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "TrainConfig":
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - set(fields))
        if unknown:
            raise InputError(f"unknown training setting(s) {unknown}; known: {sorted(fields)}")
        typed = {}
        for key, value in values.items():
            default = fields[key].default
            try:
                typed[key] = type(default)(value) if not isinstance(default, bool) else _as_bool(key, value)
            except (TypeError, ValueError):
                raise InputError(f"training setting {key}={value!r} must be a {type(default).__name__}") from None
        config = cls(**typed)
        for key in ("iterations", "batch_size", "sequence_length", "context_frames", "val_every", "val_batches",
                    "checkpoint_every", "log_every", "image_every"):
            if getattr(config, key) <= 0:
                raise InputError(f"training setting {key} must be positive, got {getattr(config, key)}")
        if config.workers < 0:
            raise InputError(f"training setting workers must be 0 or more, got {config.workers}")
        if config.context_frames >= config.sequence_length:
            raise InputError(f"context_frames={config.context_frames} must be below "
                             f"sequence_length={config.sequence_length}")
        return config

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _as_bool(key: str, value: Any) -> bool:
    if isinstance(value, bool):
        return value
    raise InputError(f"training setting {key}={value!r} must be true or false")
