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
from vidpred_ros.model.config import PRESETS, ModelConfig
from vidpred_ros.options import check, from_mapping, option


@dataclass(frozen=True)
class TrainConfig:
    """A training run's settings; the help of each is listed by `vidpred train --help` (key=value)."""

    model: str = option("cdna", "model name (cdna, dna, stp, raw, diff, with suffixes: docs/paper.md)")
    preset: str = option("paper", "layer widths", choices=tuple(sorted(PRESETS)))
    data: str = option("", "shard folder (--data)")
    out: str = option("runs/cdna", "run folder (--out)")
    iterations: int = option(100_000, "optimiser steps", low=1)
    batch_size: int = option(32, "sequences per step", low=1)
    lr: float = option(1e-3, "Adam's learning rate", above=0.0)
    sequence_length: int = option(10, "frames per training sequence", low=2)
    context_frames: int = option(2, "of which ground-truth context", low=1)
    schedule_k: float = option(900.0, "scheduled sampling's k; <= 0 feeds ground truth always")
    state_loss_weight: float = option(1e-4, "weight of the state loss beside the image loss", low=0.0)
    val_fraction: float = option(0.05, "share of the episodes held out for validation (at least one)",
                                 low=0.0, high=0.9)
    val_every: int = option(500, "steps between validations", low=1)
    val_batches: int = option(8, "batches per validation", low=1)
    checkpoint_every: int = option(500, "steps between checkpoints", low=1)
    log_every: int = option(20, "steps between TensorBoard scalars", low=1)
    image_every: int = option(2000, "steps between predicted sequences in TensorBoard", low=1)
    seed: int = option(0, "seed of the weights, the split and the sampling", low=0)
    device: str = option("auto", "torch device; auto: cuda if available, else cpu")
    bf16: bool = option(True, "bf16 autocast on CUDA and on CPUs with native bf16 (AMX, AVX-512 BF16)")
    in_memory: bool = option(True, "hold the shards on the device")
    workers: int = option(0, "threads reading batches ahead from disk (a slow disk, a GPU); on a CPU they "
                             "compete", low=0)
    threads: int = option(0, "torch CPU threads; 0 leaves PyTorch's default", low=0)
    #: Stochastic models (names with -sv2p) train in SV2P's three phases (docs/paper.md): the generative
    #: network with the latent drawn from the prior, then from the inference network without the KL term,
    #: then with the KL term's weight rising linearly to kl_weight.
    latent_prior_steps: int = option(25_000, "stochastic models, phase 1: steps with the latent from the prior "
                                             "and the inference network unused", low=0)
    latent_posterior_steps: int = option(25_000, "phase 2: steps with the latent from the inference network and "
                                                 "no KL term", low=0)
    latent_posterior_noise: bool = option(True, "phase 2 draws the latent from the posterior (SV2P); false: "
                                                "takes its mean, a channel without noise for the decoder to "
                                                "learn to read before phase 3 brings the noise back")
    kl_anneal_steps: int = option(50_000, "phase 3: steps over which the KL weight rises linearly to kl_weight",
                                  low=0)
    kl_weight: float = option(1e-3, "the KL term's weight at the end (SV2P's), on the KL of a sequence's latent "
                                    "in nats beside the per-pixel image MSE", low=0.0)
    latent_channels: int = option(0, "stochastic models: the latent's channels (0: the model name's, 1 for "
                                     "-sv2p); a global latent of a few reads more of the future", low=0, high=64)
    latent_min_logvar: float = option(-5.0, "stochastic models: the posterior's smallest log-variance (SV2P's "
                                            "-5)", low=-20.0, high=0.0)
    latent_lr_scale: float = option(1.0, "the inference network's learning rate as a multiple of lr (fine-tuning "
                                         "a trained trunk, where it alone starts fresh)", above=0.0)
    init: str = option("", "start from this checkpoint's weights, a .safetensors file or a shipped model's name "
                           "(fine-tuning; the layers that read another vector layout start fresh)")

    def __post_init__(self) -> None:
        check(self)
        if self.latent_channels and not ModelConfig.for_name(self.model, self.preset).stochastic:
            raise InputError(f"latent_channels={self.latent_channels} needs a stochastic model (-sv2p), "
                             f"got model={self.model!r}")
        if self.context_frames >= self.sequence_length:
            raise InputError(f"context_frames={self.context_frames} must be below "
                             f"sequence_length={self.sequence_length}")

    @classmethod
    def load(cls, path: str | Path | None, overrides: list[str] = (), **settings: Any) -> "TrainConfig":
        """``path`` is a YAML file or the name of a shipped one (``config/train/``); then the ``key=value``
        words of ``overrides``, then typed ``settings``, each over the one before."""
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
        return from_mapping(cls, {**values, **settings}, "training setting")

    def latent_phase(self, step: int) -> tuple[str | None, float]:
        """Where a stochastic model's latent comes from at ``step`` (None: the prior; "posterior": the
        inference network; "posterior_mean": its mean alone) and the KL term's weight then."""
        if step < self.latent_prior_steps:
            return None, 0.0
        into = step - self.latent_prior_steps - self.latent_posterior_steps
        if into < 0:
            return ("posterior" if self.latent_posterior_noise else "posterior_mean"), 0.0
        return "posterior", self.kl_weight * min(1.0, (into + 1) / self.kl_anneal_steps if self.kl_anneal_steps
                                                 else 1.0)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
