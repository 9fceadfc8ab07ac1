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


@dataclass(frozen=True)
class TrainConfig:
    model: str = "cdna"
    preset: str = "paper"
    data: str = ""
    out: str = "runs/cdna"
    iterations: int = 100_000
    batch_size: int = 32
    lr: float = 1e-3
    sequence_length: int = 10
    context_frames: int = 2
    schedule_k: float = 900.0          # scheduled sampling; <= 0 feeds ground truth always
    state_loss_weight: float = 1e-4
    val_fraction: float = 0.05
    val_every: int = 500
    val_batches: int = 8
    checkpoint_every: int = 500
    log_every: int = 20
    image_every: int = 2000            # predicted sequences to TensorBoard
    seed: int = 0
    device: str = "auto"               # auto: cuda if available, else cpu
    bf16: bool = True                  # bf16 autocast on CUDA and on CPUs with native bf16 (AMX, AVX-512 BF16)
    in_memory: bool = True             # hold the shards on the device
    workers: int = 0                   # threads reading batches ahead from disk (a slow disk, a GPU);
                                       # on a CPU they compete
    threads: int = 0                   # torch CPU threads; 0 leaves PyTorch's default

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
