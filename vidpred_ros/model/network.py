"""The paper's action-conditioned video prediction models (Finn et al. 2016).

One file for the network: the stacked ConvLSTM trunk (docs/paper.md), the
CDNA/DNA/STP heads, the raw-pixel and difference ablations, the copy-last-frame
baseline, and the two ways of unrolling them in time:

* ``forward``: B sequences, each with its own frames and actions (training with
  scheduled sampling, evaluation);
* ``rollout``: one shared context against N candidate action sequences
  (planning). The context steps, and the image encoder of the first predicted
  step, run once at batch 1; only the action-dependent part runs at batch N.

Stochastic models (``config.latent_channels > 0``, SV2P: Babaeizadeh et al.,
"Stochastic Variational Video Prediction", ICLR 2018) add a latent map z that
joins the trunk beside the actions from the last context frame on. Training
infers it from the whole sequence (``LatentTower``, q(z | x_0..x_L-1)); test
time draws it from the prior N(0, I), once per sequence or once per step, and a
rollout imagines S samples of every candidate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vidpred_ros.errors import InputError
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.layers import (
    ConvLSTMCell,
    LSTMState,
    init_xavier,
    layer_norm,
    memory_format,
    upsample,
)
from vidpred_ros.model.transforms import (
    cdna_composite,
    composite,
    dna_transform,
    normalize_kernels,
    stp_transform,
)

IDENTITY_AFFINE = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


@dataclass
class Prediction:
    """Predicted frames and what produced them, time along dim 1.

    frames (B, T, C, H, W) in [0, 1] for advection models; states (B, T, S) in
    physical units; masks (B, T, M, H, W), component 0 the previous frame, then
    the generated image (if any), then the transformed images; transforms:
    CDNA (B, T, K, k, k) kernels, DNA (B, T, k*k, H, W) per-pixel kernels,
    STP (B, T, K, 2, 3) affine maps; pixel_maps (B, T, D, H, W): probability
    maps moved by the masks and transforms exactly like the image (designated
    pixels, for planning); None where the model has none or they were not asked for.
    latent_mean, latent_logvar: the posterior a stochastic model inferred in training
    (``forward(latent="posterior")``). ``samples``: rows per candidate of a rollout
    (candidate-major: rows n*S .. n*S+S-1 are candidate n's samples); a
    deterministic model's rollout has one, whatever was asked.
    """

    frames: torch.Tensor
    states: torch.Tensor
    masks: torch.Tensor | None = None
    transforms: torch.Tensor | None = None
    pixel_maps: torch.Tensor | None = None
    latent_mean: torch.Tensor | None = None
    latent_logvar: torch.Tensor | None = None
    samples: int = 1

    FIELDS = ("frames", "states", "masks", "transforms", "pixel_maps", "latent_mean", "latent_logvar")

    def finite(self) -> Prediction:
        """Itself, or InputError if its frames or states hold NaN or infinities: a model whose weights are
        broken (or overflow on these inputs) answers that, and no score or picture should be made of it."""
        for name in ("frames", "states"):
            values = getattr(self, name)
            if not bool(torch.isfinite(values).all()):
                count = int((~torch.isfinite(values)).sum())
                raise InputError(f"the model's predicted {name} hold {count} non-finite values (NaN or "
                                 f"infinite) of {values.numel()}: its weights are broken or overflow on these "
                                 f"inputs; refusing to score it")
        return self

    @classmethod
    def concatenate(cls, parts: list[Prediction]) -> Prediction:
        """Candidates of several chunks, in order."""
        if len(parts) == 1:
            return parts[0]
        return cls(*(None if getattr(parts[0], f) is None else torch.cat([getattr(p, f) for p in parts])
                     for f in cls.FIELDS), samples=parts[0].samples)

    def by_sample(self, name: str = "frames") -> torch.Tensor:
        """A field with candidates and samples apart: (N, S, ...)."""
        values = getattr(self, name)
        return values.view(values.shape[0] // self.samples, self.samples, *values.shape[1:])


@dataclass
class _Step:
    image: torch.Tensor
    state: torch.Tensor  # normalised
    masks: torch.Tensor | None
    transforms: torch.Tensor | None
    maps: torch.Tensor | None = None  # pixel maps moved like the image


class Predictor(nn.Module):
    """Shared interface and input validation of every model and baseline."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.register_buffer("state_mean", torch.tensor(config.state_mean), persistent=False)
        self.register_buffer("state_std", torch.tensor(config.state_std), persistent=False)
        self.register_buffer("action_mean", torch.tensor(config.action_mean), persistent=False)
        self.register_buffer("action_std", torch.tensor(config.action_std), persistent=False)

    #: The precision whose memory layout the weights take wherever they are (``lay_out_for``).
    layout_precision = "fp32"
    #: Each convolution's input range on recorded pushes, by layer name (``model/int8.py``), where the
    #: checkpoint was calibrated; None where it was not.
    int8_ranges: dict[str, tuple[float, float]] | None = None

    def lay_out_for(self, precision: str) -> Predictor:
        """Lay the weights out as ``precision`` runs fastest where they are, now and after every move
        (``to``, ``cpu``, ``cuda``): channels last for fp32 on a CPU (oneDNN's convolutions take it without
        reordering, and every layer keeps the layout of its input, ``layers.memory_format``), NCHW under
        bf16 autocast, where channels last was slower for inference and training alike, and on GPUs
        (docs/benchmarks.md has the timings). The values are the same; returns the model."""
        self.layout_precision = precision
        parameter = next(self.parameters(), None)
        fast = parameter is not None and parameter.device.type == "cpu" and precision in ("fp32", "int8")
        layout = torch.channels_last if fast else torch.contiguous_format
        for weight in self.parameters():
            if weight.dim() == 4:
                weight.data = weight.data.contiguous(memory_format=layout)
        return self

    def _apply(self, fn, recurse: bool = True) -> Predictor:
        """Every move of the weights lays them out again for where they now are (``lay_out_for``)."""
        super()._apply(fn, recurse)
        return self.lay_out_for(self.layout_precision)

    def compile_steps(self, enabled: bool = True) -> bool:
        """Run each time step through ``torch.compile`` (weights frozen, so oneDNN gets them prepacked), or
        eagerly again; False where the model has no step to compile. The first call of each batch shape
        compiles (a minute or more)."""
        return False

    def forward(self, frames: torch.Tensor, states: torch.Tensor, actions: torch.Tensor,
                num_ground_truth: int | None = None, generator: torch.Generator | None = None,
                return_masks: bool = False, return_transforms: bool = False,
                latent: str | torch.Tensor | None = None) -> Prediction:
        """Predict frames 1..L-1 of B sequences of L frames.

        frames (B, L, C, H, W) in [0, 1]; states (B, L, S) of which only the first
        is read (the paper feeds the state at the start and predicts it after);
        actions (B, L-1, A): action i moves frame i to frame i+1. The first
        ``context_frames`` inputs are ground truth. After that each step feeds
        ground truth to ``num_ground_truth`` random samples of the batch and the
        model's own prediction to the rest (scheduled sampling); None feeds
        predictions only (test time).

        ``latent`` (stochastic models; ignored by deterministic ones): None draws z from the prior,
        "posterior" infers it from these frames (training; then the Prediction holds the posterior's
        mean and log-variance), "posterior_mean" takes that posterior's mean without noise, a tensor
        (B, latent_steps * latent_channels, side, side) is used as given (side: ``config.latent_side``,
        H/8 or 1). ``generator`` draws the noise of either.
        """
        batch, length = self._check_sequence(frames, states, actions)
        if num_ground_truth is not None and not 0 <= num_ground_truth <= batch:
            raise InputError(f"num_ground_truth must be in [0, {batch}], got {num_ground_truth}")
        latents, posterior = self._latents_for(frames, latent, generator)
        prediction = self._forward(frames, self._norm_state(states[:, 0]), self._norm_action(actions),
                                   num_ground_truth, generator, return_masks, return_transforms, latents)
        if posterior is not None:
            prediction.latent_mean, prediction.latent_logvar = posterior
        return prediction

    def _latents_for(self, frames: torch.Tensor, latent: str | torch.Tensor | None,
                     generator: torch.Generator | None) -> tuple[Callable[[int], torch.Tensor] | None,
                                                                 tuple[torch.Tensor, torch.Tensor] | None]:
        """The latent of every predicted step (a function of the step from the last context frame on),
        and the posterior where one was inferred."""
        config = self.config
        if not config.stochastic:
            return None, None
        batch, length = frames.shape[:2]
        side = config.latent_side
        shape = (batch, config.latent_channels, side, side)
        if latent is None:
            if config.latent_time_variant:
                return lambda step: _normal(shape, generator, frames), None
            drawn = _normal(shape, generator, frames)
            return lambda step: drawn, None
        if isinstance(latent, str):
            if latent not in ("posterior", "posterior_mean"):
                raise InputError(f"latent must be None, 'posterior', 'posterior_mean' or a tensor, got {latent!r}")
            if length != config.posterior_frames:
                raise InputError(f"the inference network reads posterior_frames={config.posterior_frames} frames, "
                                 f"got sequences of {length}")
            mean, logvar = self.posterior(frames)
            latent = mean if latent == "posterior_mean" else \
                mean + torch.exp(0.5 * logvar) * _normal(mean.shape, generator, mean)
            posterior = (mean, logvar)
        else:
            posterior = None
        steps = config.latent_steps
        _check_tensor("latent", latent, 4, {0: batch, 1: steps * config.latent_channels, 2: side, 3: side})
        parts = latent.split(config.latent_channels, dim=1)
        if config.latent_time_variant and length - config.context_frames > steps:
            raise InputError(f"a time-variant latent covers {steps} predicted steps, the sequence has "
                             f"{length - config.context_frames}")
        return (lambda step: parts[step if config.latent_time_variant else 0]), posterior

    @torch.no_grad()
    def rollout(self, context_frames: torch.Tensor, context_states: torch.Tensor,
                context_actions: torch.Tensor, actions: torch.Tensor,
                return_masks: bool = True, return_transforms: bool = True,
                chunk_size: int | None = None, pixel_maps: torch.Tensor | None = None, samples: int = 1,
                generator: torch.Generator | None = None) -> Prediction:
        """Imagine N candidate futures of T steps from one shared context of K frames.

        Tensors or NumPy arrays (float64 is taken as float32, on the model's device):
        context_frames (K, C, H, W) in [0, 1], K >= context_frames of the config;
        context_states (K, S), of which the first is read; context_actions (K-1, A),
        the recorded actions between the context frames; actions (N, T, A), the
        candidates, action t moving predicted frame t-1 (the last context frame
        for t = 0) to frame t. Returns a Prediction over the T future frames.
        ``chunk_size`` bounds memory: the context is computed once, then the
        candidates are imagined that many at a time. ``pixel_maps`` (D, H, W),
        ``samples``, ``generator``: see ``imagine``.
        """
        device = next(self.parameters(), torch.zeros(0)).device
        context_frames, context_states, context_actions, actions = (
            _as_tensor(v, device) for v in (context_frames, context_states, context_actions, actions))
        context = self.encode_context(context_frames, context_states, context_actions)
        _check_tensor("actions", actions, 3, {2: self.config.action_dim})
        if chunk_size is not None and chunk_size <= 0:
            raise InputError(f"chunk_size must be positive, got {chunk_size}")
        return Prediction.concatenate([self.imagine(context, chunk, return_masks, return_transforms, pixel_maps,
                                                    samples=samples, generator=generator)
                                       for chunk in actions.split(chunk_size or max(1, actions.shape[0]))])

    @torch.no_grad()
    def encode_context(self, context_frames: torch.Tensor, context_states: torch.Tensor,
                       context_actions: torch.Tensor) -> tuple:
        """Run the shared context once (batch 1); ``imagine`` continues from the result."""
        self._check_context(context_frames, context_states, context_actions)
        return self._warm_up(context_frames, self._norm_state(context_states[:1]),
                             self._norm_action(context_actions[None])[0])

    @torch.no_grad()
    def imagine(self, context: tuple, actions: torch.Tensor, return_masks: bool = True,
                return_transforms: bool = True, pixel_maps: torch.Tensor | None = None,
                after_step: Callable[[int], None] | None = None, samples: int = 1,
                generator: torch.Generator | None = None) -> Prediction:
        """N candidate futures (N, T, A) from an ``encode_context`` result; never changes it.

        ``pixel_maps`` (D, H, W): non-negative maps over the last context frame
        (e.g. one-hot at designated pixels), pushed through every step's masks and
        transforms like the image, with no mass for the generated-pixel channel
        (docs/planning.md); returned as ``pixel_maps`` (N, T, D, H, W).
        ``after_step(t)`` runs after each predicted step; whatever it raises ends
        the rollout there (a caller's deadline, a node that is stopping).
        ``samples``: futures per candidate, each with its own latent from the prior
        drawn with ``generator``; the Prediction holds N * S rows (``Prediction.samples``).
        A deterministic model has one future per candidate and returns that one.
        """
        if not isinstance(samples, int) or samples < 1:
            raise InputError(f"samples must be a positive integer, got {samples!r}")
        _check_tensor("actions", actions, 3, {2: self.config.action_dim})
        if actions.shape[0] == 0 or actions.shape[1] == 0:
            raise InputError(f"actions must hold at least one candidate of one step, got shape {tuple(actions.shape)}")
        _check_finite("actions", actions)
        if pixel_maps is not None:
            self._check_pixel_maps(pixel_maps)
        samples = samples if self.config.stochastic else 1
        actions = actions.repeat_interleave(samples, dim=0) if samples > 1 else actions
        prediction = self._imagine(context, self._norm_action(actions), return_masks, return_transforms, pixel_maps,
                                   after_step or (lambda t: None), generator)
        prediction.samples = samples
        return prediction

    # -- normalisation of the robot vectors ---------------------------------------------------
    def _norm_state(self, state: torch.Tensor) -> torch.Tensor:
        return (state - self.state_mean) / self.state_std

    def _norm_action(self, action: torch.Tensor) -> torch.Tensor:
        return (action - self.action_mean) / self.action_std

    def _denorm_state(self, state: torch.Tensor) -> torch.Tensor:
        return state * self.state_std + self.state_mean

    # -- validation ---------------------------------------------------------------------------
    def _check_image_dims(self, name: str, tensor: torch.Tensor) -> None:
        c, s = self.config.image_channels, self.config.image_size
        if tuple(tensor.shape[-3:]) != (c, s, s):
            raise InputError(f"{name} must have images of shape ({c}, {s}, {s}) (C, H, W), "
                             f"got shape {tuple(tensor.shape)}")
        _check_finite(name, tensor)

    def _check_sequence(self, frames: torch.Tensor, states: torch.Tensor,
                        actions: torch.Tensor) -> tuple[int, int]:
        _check_tensor("frames", frames, 5)
        self._check_image_dims("frames", frames)
        batch, length = frames.shape[:2]
        if length < self.config.context_frames + 1:
            raise InputError(f"frames must hold more than context_frames={self.config.context_frames} "
                             f"frames, got {length}")
        _check_tensor("states", states, 3, {0: batch, 1: length, 2: self.config.state_dim})
        _check_tensor("actions", actions, 3, {0: batch, 1: length - 1, 2: self.config.action_dim})
        _check_finite("states", states)
        _check_finite("actions", actions)
        return batch, length

    def _check_context(self, frames: torch.Tensor, states: torch.Tensor, actions: torch.Tensor) -> None:
        _check_tensor("context_frames", frames, 4)
        self._check_image_dims("context_frames", frames)
        count = frames.shape[0]
        if count < self.config.context_frames:
            raise InputError(f"context_frames holds {count} frame(s) but the model needs at least "
                             f"{self.config.context_frames}")
        _check_tensor("context_states", states, 2, {0: count, 1: self.config.state_dim})
        _check_tensor("context_actions", actions, 2, {0: count - 1, 1: self.config.action_dim})
        _check_finite("context_states", states)
        _check_finite("context_actions", actions)

    def _check_pixel_maps(self, maps: torch.Tensor) -> None:
        s = self.config.image_size
        _check_tensor("pixel_maps", maps, 3, {1: s, 2: s})
        _check_finite("pixel_maps", maps)
        if maps.shape[0] == 0 or (maps < 0).any():
            raise InputError(f"pixel_maps must hold at least one non-negative map, got shape {tuple(maps.shape)}")

    def _forward(self, frames, state, actions, num_ground_truth, generator, return_masks,
                 return_transforms, latents) -> Prediction:
        raise NotImplementedError

    def _warm_up(self, frames, state, context_actions) -> tuple:
        """Run the shared context once; returns what ``_imagine`` continues from."""
        raise NotImplementedError

    def _imagine(self, context: tuple, actions, return_masks, return_transforms, pixel_maps,
                 after_step: Callable[[int], None], generator: torch.Generator | None) -> Prediction:
        raise NotImplementedError


def add_layers(module: nn.Module, config: ModelConfig, cell: type[nn.Module]) -> tuple[int, int, int]:
    """The trunk's and heads' layers of ``config`` as attributes of ``module``, with ``cell(in_channels,
    channels)`` as the ConvLSTM: the one layer plan of the model and of the plain reference network
    (``model/plain.py``), whose parameter names are the same. Returns (generated image channels,
    transformed images, masks)."""
    s, kernel = config.lstm_sizes, config.kernel_size
    m = module
    m.enc0 = nn.Conv2d(config.image_channels, s[0], 5, stride=2, padding=2, bias=False)
    m.enc0_norm = layer_norm(s[0])
    m.lstm1, m.norm1 = cell(s[0], s[0]), layer_norm(s[0])
    m.lstm2, m.norm2 = cell(s[0], s[1]), layer_norm(s[1])
    m.enc1 = nn.Conv2d(s[1], s[1], 3, stride=2, padding=1)
    m.lstm3, m.norm3 = cell(s[1], s[2]), layer_norm(s[2])
    m.lstm4, m.norm4 = cell(s[2], s[3]), layer_norm(s[3])
    m.enc2 = nn.Conv2d(s[3], s[3], 3, stride=2, padding=1)
    robot_channels = config.state_dim + config.action_dim if config.use_state else 0
    m.enc3 = nn.Conv2d(s[3] + robot_channels, s[3], 1)
    if config.latent_channels:  # the latent's own 1x1 weights into the same layer: one path to train apart
        m.latent_in = nn.Conv2d(config.latent_channels, s[3], 1, bias=False)
    m.lstm5, m.norm5 = cell(s[3], s[4]), layer_norm(s[4])
    m.enc4 = upsample(s[4], config.upsample)
    m.lstm6, m.norm6 = cell(s[4], s[5]), layer_norm(s[5])
    c6 = s[5] + (s[1] if config.skips else 0)
    m.enc5 = upsample(c6, config.upsample)
    m.lstm7, m.norm7 = cell(c6, s[6]), layer_norm(s[6])
    c7 = s[6] + (s[0] if config.skips else 0)
    # Linear (no ReLU, which the 2016 code left on these three) so the generated image can be dark.
    m.enc6 = upsample(c7, config.upsample, bias=False)
    m.enc6_norm = layer_norm(c7)

    generated = config.image_channels if (config.generate_pixels or not config.is_advection) else 0
    dna_channels = kernel * kernel if config.kind == "dna" else 0
    m.enc7 = nn.Conv2d(c7, generated + dna_channels, 1) if generated + dna_channels else None
    m.state_pred = nn.Linear(config.state_dim + config.action_dim, config.state_dim)

    flat = s[4] * (config.image_size // 8) ** 2
    transformed = {"cdna": config.num_transforms, "stp": config.num_transforms, "dna": 1}.get(config.kind, 0)
    if config.kind == "cdna":
        m.cdna_kernels = nn.Linear(flat, config.num_transforms * kernel * kernel)
    if config.kind == "stp":
        m.stp_hidden = nn.Linear(flat, config.stp_hidden)
        m.stp_affine = nn.Linear(config.stp_hidden, config.num_transforms * 6)
    masks = 0
    if config.is_advection:
        masks = 1 + (1 if generated else 0) + transformed - (1 if config.drop_last_transform else 0)
        m.mask_logits = nn.Conv2d(c7, masks, 1)
    if config.latent_heads:
        add_latent_heads(m, config, generated + dna_channels, masks)
    return generated, transformed, masks


#: The latent's own weights into the heads (``latent_heads``): the vector transform head (CDNA's kernels or
#: STP's hidden layer), the per-pixel DNA kernels and generated pixels, the masks.
LATENT_HEADS = ("latent_transforms", "latent_pixels", "latent_masks")


def add_latent_heads(module: nn.Module, config: ModelConfig, pixel_channels: int, masks: int) -> None:
    """The latent's weights into the heads ``config`` builds (``VideoPredictor`` starts them at zero). The
    vector heads (CDNA, STP) read the whole latent; the per-pixel ones read its value at the pixel's 1/8
    position through 1x1 weights."""
    flat, channels = config.latent_channels * config.latent_side ** 2, config.latent_channels
    vector = {"cdna": config.num_transforms * config.kernel_size ** 2, "stp": config.stp_hidden}.get(config.kind, 0)
    layers = {"latent_transforms": nn.Linear(flat, vector, bias=False) if vector else None,
              "latent_pixels": nn.Conv2d(channels, pixel_channels, 1, bias=False) if pixel_channels else None,
              "latent_masks": nn.Conv2d(channels, masks, 1, bias=False) if masks else None}
    for name, layer in layers.items():
        if layer is not None:
            setattr(module, name, layer)


class LatentTower(nn.Module):
    """SV2P's inference network q(z | x_0..x_L-1): the whole training sequence stacked along the channels,
    three stride-2 convolutions (ReLU, layer norm) to 1/8 of the side, then the mean and log-variance of
    one latent map (or, read from the whole map, one vector) per sequence or per predicted step."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        widths = config.latent_tower
        inputs = (config.image_channels * config.posterior_frames, *widths[:-1])
        self.convs = nn.ModuleList(nn.Conv2d(i, o, 3, stride=2, padding=1) for i, o in zip(inputs, widths, strict=True))
        self.norms = nn.ModuleList(layer_norm(w) for w in widths)
        outputs = config.latent_channels * config.latent_steps
        # A global latent's heads span the whole 1/8 map (SVG's encoder ends so, a 4x4 convolution to 1x1):
        # averaging the map first would wash out a small moving object against the still background.
        kernel, padding = (config.image_size // 8, 0) if config.latent_global else (3, 1)
        self.mean = nn.Conv2d(widths[-1], outputs, kernel, padding=padding)
        self.logvar = nn.Conv2d(widths[-1], outputs, kernel, padding=padding)
        # Over the batch and the positions; at test time the running statistics of training.
        self.mean_norm = nn.BatchNorm2d(outputs, affine=False) if config.latent_batch_norm else nn.Identity()
        self.min_logvar = config.latent_min_logvar  # SV2P's latent_std_min: no latent is ever quite a point

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = frames.flatten(1, 2)
        x = x.contiguous(memory_format=memory_format(self.convs[0].weight))
        for conv, norm in zip(self.convs, self.norms, strict=True):
            x = norm(F.relu(conv(x)))
        return self.mean_norm(self.mean(x)), self.logvar(x).clamp(min=self.min_logvar)


def kl_to_prior(mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, exp(logvar)) || N(0, I)) of each sample (B,), in nats: summed over the latent's values."""
    return 0.5 * (logvar.exp() + mean.square() - 1.0 - logvar).flatten(1).sum(1)


def _normal(shape: tuple[int, ...], generator: torch.Generator | None, like: torch.Tensor) -> torch.Tensor:
    """Standard normal noise drawn by ``generator`` (on its own device), as ``like``'s device and dtype."""
    device = generator.device if generator is not None else like.device
    return torch.randn(shape, generator=generator, device=device).to(like.device, like.dtype)


class VideoPredictor(Predictor):
    """CDNA, DNA, STP and the raw/diff ablations on the shared stacked ConvLSTM trunk."""

    def __init__(self, config: ModelConfig):
        super().__init__(config)
        if config.kind not in ("cdna", "dna", "stp", "raw", "diff"):
            raise InputError(f"VideoPredictor cannot build kind={config.kind!r}")
        self.generated_channels, self.num_transformed, self.num_masks = add_layers(self, config, ConvLSTMCell)
        self.posterior = LatentTower(config) if config.stochastic else None
        init_xavier(self)
        if config.is_advection and config.background_init is not None:
            # Start with the background mask at background_init, the other masks sharing the rest.
            with torch.no_grad():
                odds = config.background_init * (self.num_masks - 1) / (1.0 - config.background_init)
                self.mask_logits.bias[0] = math.log(odds)
        for name in LATENT_HEADS:  # from zero: the model starts as the one without them, whatever the latent
            if hasattr(self, name):
                nn.init.zeros_(getattr(self, name).weight)
        if config.kind == "stp":
            # Start every transformer exactly at the identity map.
            nn.init.zeros_(self.stp_affine.weight)
            with torch.no_grad():
                self.stp_affine.bias.copy_(torch.tensor(IDENTITY_AFFINE).repeat(config.num_transforms))

    def compile_steps(self, enabled: bool = True) -> bool:
        if enabled and "_step" not in self.__dict__:
            import torch._inductor.config as inductor

            inductor.freezing = True  # constant weights
            self._step = torch.compile(self._step, dynamic=False)
        elif not enabled:
            self.__dict__.pop("_step", None)  # the class's eager method again
        return True

    # -- one time step, split where the actions enter ------------------------------------------
    def _encode(self, image: torch.Tensor, lstm: list[LSTMState | None]) -> tuple[torch.Tensor, ...]:
        """Layers below the action input; they see only the image, so a shared image runs once."""
        image = image.contiguous(memory_format=memory_format(self.enc0.weight))  # every layer follows the input's
        enc0 = F.relu(self.enc0_norm(self.enc0(image)))
        hidden1, lstm[0] = self.lstm1(enc0, lstm[0])
        hidden2, lstm[1] = self.lstm2(self.norm1(hidden1), lstm[1])
        enc1 = F.relu(self.enc1(self.norm2(hidden2)))
        hidden3, lstm[2] = self.lstm3(enc1, lstm[2])
        hidden4, lstm[3] = self.lstm4(self.norm3(hidden3), lstm[3])
        enc2 = F.relu(self.enc2(self.norm4(hidden4)))
        return enc0, enc1, enc2

    def _decode(self, prev_image: torch.Tensor, enc0: torch.Tensor, enc1: torch.Tensor, enc2: torch.Tensor,
                state: torch.Tensor, action: torch.Tensor, lstm: list[LSTMState | None],
                want_masks: bool, want_transforms: bool, maps: torch.Tensor | None = None,
                latent: torch.Tensor | None = None) -> _Step:
        config = self.config
        robot = torch.cat([action, state], dim=1)
        if config.use_state:
            tiled = robot[:, :, None, None].expand(-1, -1, enc2.shape[2], enc2.shape[3])
            enc2 = torch.cat([enc2, tiled.to(enc2.dtype)], dim=1)
        enc3 = self.enc3(enc2)
        if latent is not None:  # the context steps see none: they are the same for every sample
            enc3 = enc3 + self.latent_in(latent.to(enc3.dtype))  # a global latent's (B, C, 1, 1) broadcasts
        enc3 = F.relu(enc3)
        hidden5, lstm[4] = self.lstm5(enc3, lstm[4])
        hidden5 = self.norm5(hidden5)
        enc4 = F.relu(self.enc4(hidden5))
        hidden6, lstm[5] = self.lstm6(enc4, lstm[5])
        hidden6 = self.norm6(hidden6)
        if config.skips:
            hidden6 = torch.cat([hidden6, enc1], dim=1)
        enc5 = F.relu(self.enc5(hidden6))
        hidden7, lstm[6] = self.lstm7(enc5, lstm[6])
        hidden7 = self.norm7(hidden7)
        if config.skips:
            hidden7 = torch.cat([hidden7, enc0], dim=1)
        enc6 = self.enc6_norm(self.enc6(hidden7))
        enc7 = self.enc7(enc6) if self.enc7 is not None else None
        heads = config.latent_heads and latent is not None
        if heads:
            latent = latent.to(enc6.dtype)
            # A global latent's (B, C, 1, 1) broadcasts over the pixels; a map repeats over its 8x8 blocks.
            per_pixel = latent if latent.shape[-1] == 1 else F.interpolate(latent, size=enc6.shape[-2:])
            if enc7 is not None:
                enc7 = enc7 + self.latent_pixels(per_pixel)
        next_state = self.state_pred(robot.to(self.state_pred.weight.dtype))

        if config.kind == "raw":
            return _Step(torch.sigmoid(enc7), next_state, None, None)
        if config.kind == "diff":
            return _Step(prev_image + enc7, next_state, None, None)

        generated = enc7[:, :self.generated_channels] if self.generated_channels else None
        if config.kind == "dna":
            transforms = normalize_kernels(enc7[:, self.generated_channels:], dim=1)
        else:
            flat = hidden5.flatten(1)
            head = self.cdna_kernels if config.kind == "cdna" else self.stp_hidden
            logits = head(flat)
            if heads:
                logits = logits + self.latent_transforms(latent.flatten(1))
            if config.kind == "cdna":
                kernel = config.kernel_size
                transforms = normalize_kernels(logits.view(-1, config.num_transforms, kernel, kernel), dim=(2, 3))
            else:
                transforms = self.stp_affine(F.relu(logits)).view(-1, config.num_transforms, 2, 3)
        mask_logits = self.mask_logits(enc6)
        if heads:
            mask_logits = mask_logits + self.latent_masks(per_pixel)
        masks = torch.softmax(mask_logits, dim=1)
        # Pixel maps ride along as extra channels: one pass of the transforms moves both.
        channels = prev_image.shape[1]
        moved = self._move(prev_image if maps is None else torch.cat([prev_image, maps], 1),
                           transforms, masks)
        image = moved[:, :channels]
        if generated is not None:
            image = torch.addcmul(image, torch.sigmoid(generated), masks[:, 1:2])
        return _Step(image, next_state, masks if want_masks else None,
                     transforms if want_transforms else None, None if maps is None else moved[:, channels:])

    def _move(self, images: torch.Tensor, transforms: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) images, any C: kept under mask 0 plus their transformed copies under theirs.

        The generated image's mask (1, where the model has one) is left out: the
        caller adds the generated image to the frame; pixel maps get nothing there,
        so no probability mass comes from nowhere.
        """
        moved_masks = masks[:, 2 if self.generated_channels else 1:]
        if self.config.kind == "cdna":
            moved = cdna_composite(images, transforms[:, :moved_masks.shape[1]], moved_masks)
        else:
            transformed = dna_transform(images, transforms).unsqueeze(1) if self.config.kind == "dna" \
                else stp_transform(images, transforms)
            moved = composite([transformed[:, :moved_masks.shape[1]]], moved_masks)  # drop_last_transform
        return moved.addcmul_(images, masks[:, :1].to(moved.dtype))

    def _step(self, image: torch.Tensor, state: torch.Tensor, action: torch.Tensor,
              lstm: list[LSTMState | None], want_masks: bool = False, want_transforms: bool = False,
              maps: torch.Tensor | None = None, latent: torch.Tensor | None = None) -> _Step:
        """One step; an image batch of 1 against an action batch of N is encoded once. ``latent``: a
        stochastic model's z for this step (None: zeros, the context steps)."""
        enc0, enc1, enc2 = self._encode(image, lstm)
        batch = action.shape[0]
        if image.shape[0] != batch:
            enc0, enc1, enc2, image, state = (_expand(t, batch) for t in (enc0, enc1, enc2, image, state))
            lstm[:] = [None if s is None else (_expand(s[0], batch), _expand(s[1], batch)) for s in lstm]
        return self._decode(image, enc0, enc1, enc2, state, action, lstm, want_masks, want_transforms, maps, latent)

    def _forward(self, frames, state, actions, num_ground_truth, generator, return_masks,
                 return_transforms, latents) -> Prediction:
        batch, length = frames.shape[:2]
        lstm: list[LSTMState | None] = [None] * 7
        steps: list[_Step] = []
        last_context = self.config.context_frames - 1
        for i in range(length - 1):
            image = frames[:, i]
            if i >= self.config.context_frames:
                image = _scheduled_input(image, steps[-1].image, num_ground_truth, generator)
            latent = latents(i - last_context) if latents is not None and i >= last_context else None
            step = self._step(image, state, actions[:, i], lstm, return_masks, return_transforms, latent=latent)
            state = step.state
            steps.append(step)
        return self._stack(steps)

    def _warm_up(self, frames, state, context_actions) -> tuple:
        lstm: list[LSTMState | None] = [None] * 7
        for i in range(frames.shape[0] - 1):
            state = self._step(frames[i:i + 1], state, context_actions[i:i + 1], lstm).state
        return lstm, state, frames[-1:]

    def _imagine(self, context: tuple, actions, return_masks, return_transforms, pixel_maps,
                 after_step: Callable[[int], None], generator: torch.Generator | None) -> Prediction:
        lstm, state, image = context
        lstm = list(lstm)  # each chunk expands its own copy; the context tensors are never changed
        track = pixel_maps is not None
        if track and not self.config.is_advection:
            raise InputError(f"pixel_maps need a pixel-advection model (cdna, dna, stp or copy); "
                             f"{self.config.kind} regresses pixels")
        maps = pixel_maps.to(image.dtype)[None].expand(actions.shape[0], -1, -1, -1) if track else None
        steps: list[_Step] = []
        shape = (actions.shape[0], self.config.latent_channels, *[self.config.latent_side] * 2)
        drawn = _normal(shape, generator, image) if self.config.stochastic else None
        for t in range(actions.shape[1]):
            if self.config.latent_time_variant and t:
                drawn = _normal(shape, generator, image)
            step = self._step(image, state, actions[:, t], lstm, return_masks, return_transforms, maps, drawn)
            image, state, maps = step.image, step.state, step.maps
            steps.append(step)
            after_step(t)
        return self._stack(steps)

    def _stack(self, steps: list[_Step]) -> Prediction:
        def stacked(values: list[torch.Tensor | None]) -> torch.Tensor | None:
            return None if not values or values[0] is None else torch.stack(values, dim=1)

        return Prediction(frames=torch.stack([s.image for s in steps], dim=1),
                          states=self._denorm_state(torch.stack([s.state for s in steps], dim=1)),
                          masks=stacked([s.masks for s in steps]),
                          transforms=stacked([s.transforms for s in steps]),
                          pixel_maps=stacked([s.maps for s in steps]))


class CopyLastFrame(Predictor):
    """Baseline: every future frame is the last observed one; the state does not change."""

    def _forward(self, frames, state, actions, num_ground_truth, generator, return_masks,
                 return_transforms, latents) -> Prediction:
        context = self.config.context_frames
        inputs = torch.arange(frames.shape[1] - 1, device=frames.device).clamp(max=context - 1)
        predicted = frames[:, inputs]
        states = self._denorm_state(state)[:, None].expand(-1, predicted.shape[1], -1)
        return Prediction(frames=predicted, states=states)

    def _warm_up(self, frames, state, context_actions) -> tuple:
        return frames[-1], state

    def _imagine(self, context: tuple, actions, return_masks, return_transforms, pixel_maps,
                 after_step: Callable[[int], None], generator: torch.Generator | None) -> Prediction:
        frame, state = context
        count, horizon = actions.shape[:2]
        predicted = frame[None, None].expand(count, horizon, *frame.shape)
        states = self._denorm_state(state)[:, None].expand(count, horizon, -1)
        maps = None if pixel_maps is None else pixel_maps.to(frame.dtype)[None, None].expand(
            count, horizon, *pixel_maps.shape)
        return Prediction(frames=predicted, states=states, pixel_maps=maps)


def build_model(config: ModelConfig) -> Predictor:
    """The model (or baseline) that a config describes, freshly initialised, its weights laid out for fp32
    where they are (``Predictor.lay_out_for``)."""
    model = CopyLastFrame(config) if config.kind == "copy" else VideoPredictor(config)
    return model.lay_out_for("fp32")


def scheduled_sampling_count(iteration: int, batch_size: int, schedule_k: float = 900.0) -> int:
    """Ground-truth inputs per batch at a training iteration: round(B k / (k + exp(iter / k))), the paper's
    inverse sigmoid decay with k = ``schedule_k``.

    ``schedule_k <= 0`` switches scheduled sampling off (all ground truth), as k = -1 did in
    the original. Python's round, like tf.round, rounds halves to even.
    """
    if schedule_k <= 0:
        return batch_size
    if iteration / schedule_k > 700:  # exp would overflow; the count has long been zero
        return 0
    return int(round(batch_size * schedule_k / (schedule_k + math.exp(iteration / schedule_k))))


def _scheduled_input(truth: torch.Tensor, predicted: torch.Tensor, num_ground_truth: int | None,
                     generator: torch.Generator | None) -> torch.Tensor:
    """Feed ground truth to a fresh random subset of num_ground_truth samples, predictions elsewhere."""
    batch = truth.shape[0]
    if not num_ground_truth:
        return predicted
    if num_ground_truth >= batch:
        return truth
    order = torch.randperm(batch, generator=generator, device="cpu").to(truth.device)
    use_truth = torch.zeros(batch, dtype=torch.bool, device=truth.device)
    use_truth[order[:num_ground_truth]] = True
    return torch.where(use_truth[:, None, None, None], truth, predicted)


def _expand(tensor: torch.Tensor, batch: int) -> torch.Tensor:
    return tensor.expand(batch, *tensor.shape[1:])


def _as_tensor(value: object, device: torch.device) -> object:
    """A NumPy array as a float32 tensor on ``device``; anything else as it is (``_check_tensor`` names it)."""
    if isinstance(value, np.ndarray) and (np.issubdtype(value.dtype, np.floating) or
                                          np.issubdtype(value.dtype, np.integer)):
        return torch.from_numpy(np.ascontiguousarray(value, dtype=np.float32)).to(device)
    return value


def _check_tensor(name: str, tensor: object, ndim: int, sizes: dict[int, int] | None = None) -> None:
    if not isinstance(tensor, torch.Tensor):
        raise InputError(f"{name} must be a torch.Tensor, got {type(tensor).__name__}")
    if not tensor.is_floating_point():
        raise InputError(f"{name} must be a floating-point tensor, got dtype {tensor.dtype}")
    if tensor.ndim != ndim:
        raise InputError(f"{name} must have {ndim} dimensions, got shape {tuple(tensor.shape)}")
    for dim, size in (sizes or {}).items():
        if tensor.shape[dim] != size:
            raise InputError(f"{name} must have size {size} in dimension {dim}, got shape {tuple(tensor.shape)}")


def _check_finite(name: str, tensor: torch.Tensor) -> None:
    if not torch.isfinite(tensor).all():
        raise InputError(f"{name} contains non-finite values (NaN or inf)")
