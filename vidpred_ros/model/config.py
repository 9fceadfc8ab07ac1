"""Model configuration: everything needed to rebuild a model from its weights alone.

A ``ModelConfig`` travels inside every checkpoint (as JSON in the safetensors
header), so a checkpoint file is self-describing. Model names such as
``cdna-noskip`` are parsed here, once, for the CLI, the configs and the node.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from vidpred_ros import typed_json
from vidpred_ros.errors import InputError
from vidpred_ros.options import check, option

#: Per-layer ConvLSTM widths (hidden1..hidden7). ``paper`` is the original's
#: ``lstm_size``; ``small`` keeps every layer at a quarter of the width and
#: hidden5 at 3/16, so that every model costs under 1/16 of the paper's
#: multiply-accumulates per predicted frame (checked by a test).
PRESETS: dict[str, tuple[int, ...]] = {
    "paper": (32, 32, 64, 64, 128, 64, 32),
    "small": (8, 8, 16, 16, 24, 16, 8),
}

#: ``cdna``/``dna``/``stp``: the paper's pixel-advection models. ``raw`` and
#: ``diff``: the paper's ablations that regress pixels or the frame difference
#: on the same trunk. ``copy``: the copy-last-frame baseline (no parameters).
KINDS: tuple[str, ...] = ("cdna", "dna", "stp", "raw", "diff", "copy")

#: Name suffixes that switch ablations and options on, e.g. ``dna-noaction``.
NAME_SUFFIXES: dict[str, dict[str, Any]] = {
    "noskip": {"skips": False},
    "noaction": {"use_state": False},
    "faithful": {"drop_last_transform": True},
    "gen": {"generate_pixels": True},
    "nogen": {"generate_pixels": False},
    "deconv": {"upsample": "transposed", "background_init": None},
    "sv2p": {"latent_channels": 1},
    "tv": {"latent_time_variant": True},
    "global": {"latent_global": True},
    "bn": {"latent_batch_norm": True},
    "heads": {"latent_heads": True},
}

#: The inference network's convolution widths: SV2P's three stride-2 layers, beside either trunk. It runs
#: once per training sequence and never at test time, so its width costs little (docs/paper.md).
LATENT_TOWER = (32, 64, 64)

#: How the decoder doubles its resolution: "resize" (nearest-neighbour x2, then a 3x3 convolution) or
#: "transposed" (the 2016 code's 3x3 stride-2 transposed convolutions, whose output pixels get 1, 2, 2
#: or 4 taps by parity and print a checkerboard into the 1x1 mask heads).
UPSAMPLING = ("resize", "transposed")

#: The widest ConvLSTM: the integer settings have upper bounds, so a checkpoint header or config asking for
#: more is refused before anything is allocated (an image of 32768 pixels a side would ask for hundreds of GB).
MAX_WIDTH = 1024
#: A model config is a flat object of a few dozen fields: a header far larger is not one.
MAX_CONFIG_BYTES = 64 * 1024

#: Fields that checkpoints written before they existed lack, with the value that describes those models.
ADDED_FIELDS = {"upsample": "transposed", "background_init": None, "latent_channels": 0,
                "latent_time_variant": False, "latent_global": False, "posterior_frames": 10,
                "latent_tower": list(LATENT_TOWER), "latent_min_logvar": -5.0, "latent_batch_norm": False,
                "latent_heads": False}

@dataclass(frozen=True)
class ModelConfig:
    """Architecture and input conventions of one model, each setting checked where it is declared.

    ``state_mean``/``state_std`` and ``action_mean``/``action_std`` normalise the
    robot vectors inside the model, so callers always pass physical units.
    """

    kind: str = option("cdna", "the pixel-advection models cdna, dna, stp; the ablations raw, diff; the copy "
                               "baseline", choices=KINDS)
    preset: str = option("paper", "the layer widths' name (lstm_sizes holds them)")
    image_size: int = option(64, "side of the square images, a multiple of 8 (three stride-2 stages)", low=8,
                             high=512)
    image_channels: int = option(3, "colour channels", low=1, high=4)
    state_dim: int = option(5, "robot state vector length", low=1, high=256)
    action_dim: int = option(5, "action vector length", low=1, high=256)
    context_frames: int = option(2, "ground-truth frames before the first prediction", low=1, high=32)
    lstm_sizes: tuple[int, ...] = option(PRESETS["paper"], "ConvLSTM widths hidden1..hidden7", low=1,
                                         high=MAX_WIDTH, length=7)
    num_transforms: int = option(10, "CDNA kernels or STP transformers", low=1, high=64)
    kernel_size: int = option(5, "CDNA and DNA kernel side, odd", low=1, high=15)
    stp_hidden: int = option(100, "STP's hidden layer width", low=1, high=4096)
    use_state: bool = option(True, "feed the state and action to the trunk (False: the no-action ablation)")
    skips: bool = option(True, "the skip connections into hidden6 and hidden7")
    #: The paper says all models may; the original DNA code had none, so DNA defaults to False (``for_name``).
    generate_pixels: bool = option(True, "composite a generated image too")
    #: The 2016 code zipped 11 candidate images with 10 masks and silently dropped the last transform.
    drop_last_transform: bool = option(False, "drop the last transform, as the 2016 code did (\"faithful\")")
    upsample: str = option("resize", "how the decoder doubles its resolution", choices=UPSAMPLING)
    #: Copying a static pixel through the background or through an identity kernel gives the same image, so
    #: training hardly moves the split between the two from where it starts.
    background_init: float | None = option(0.9, "the background mask's initial weight (the mask head's bias), "
                                                "in (0, 1); None: a zero bias, the 2016 code's uniform start",
                                           above=0.0)
    #: Stochastic models (Babaeizadeh et al. 2018, SV2P; docs/paper.md): a latent map of this many
    #: channels at 1/8 of the image's side joins the trunk where the actions do.
    latent_channels: int = option(0, "SV2P latent channels at 1/8 of the image side; 0: deterministic", low=0,
                                  high=64)
    latent_time_variant: bool = option(False, "a latent of its own for every predicted step (SV2P's time-variant "
                                              "model; else one per sequence)")
    #: A few numbers for the whole scene (as SVG's vector z, Denton & Fergus 2018) rather than a map: hidden
    #: physics is a few numbers per object, and a prior over a handful of dimensions is covered by a hundred
    #: draws, where one over a 64-value map is not.
    latent_global: bool = option(False, "one latent vector for the whole image, given to every position of "
                                        "the trunk's 1/8 map; else a map of its own value per position")
    #: Batch-normalised posterior means (BN-VAE: Zhu et al., "A Batch Normalized Inference Network Keeps the
    #: KL Vanishing Away", ACL 2020, https://arxiv.org/abs/2004.12585), without a learned scale or shift:
    #: over a batch the means have mean 0 and variance 1, so the inference network cannot send one constant
    #: for every sequence, and what it sends spans the prior that test-time draws come from.
    latent_batch_norm: bool = option(False, "batch-normalise the posterior's means over the training batch "
                                            "(BN-VAE; else SV2P's free means)")
    #: Through the trunk alone the latent reaches the kernels and masks through four ConvLSTM layers that
    #: learnt to predict without it, and a fine-tuned decoder hardly answers it (docs/paper.md). Weights of
    #: its own into each head's logits, from zero, give it one linear step to where pixels move.
    latent_heads: bool = option(False, "the latent also enters the transform, generated-pixel and mask heads' "
                                       "logits, through weights of its own that start at zero")
    posterior_frames: int = option(10, "frames the inference network reads: the training sequence's length",
                                   low=2, high=64)
    latent_tower: tuple[int, ...] = option(LATENT_TOWER, "the inference network's widths", low=1,
                                           high=MAX_WIDTH, length=3)
    #: SV2P's -5 keeps every posterior at least 0.08 wide; a lower floor allows narrower ones (docs/paper.md).
    latent_min_logvar: float = option(-5.0, "the posterior's smallest log-variance (SV2P's -5)", low=-20.0,
                                      high=0.0)
    frame_rate_hz: float = option(10.0, "the training data's frame rate", above=0.0, high=1000.0)
    state_mean: tuple[float, ...] = option((), "the training data's state mean (physical units); empty: zeros")
    state_std: tuple[float, ...] = option((), "its standard deviation, positive; empty: ones", above=0.0)
    action_mean: tuple[float, ...] = option((), "the training data's action mean; empty: zeros")
    action_std: tuple[float, ...] = option((), "its standard deviation, positive; empty: ones", above=0.0)
    #: A node refuses a robot mapping whose layout differs.
    state_names: tuple[str, ...] = option((), "the state vector's layout the model was trained on; empty: unknown")
    action_names: tuple[str, ...] = option((), "the action vector's layout; empty: unknown")

    def __post_init__(self) -> None:
        check(self)
        if self.image_size % 8:
            raise InputError(f"image_size must be a multiple of 8 (three stride-2 stages), got {self.image_size}")
        if self.kernel_size % 2 == 0:
            raise InputError(f"kernel_size must be odd, got {self.kernel_size}")
        for prefix, dim in (("state", self.state_dim), ("action", self.action_dim)):
            mean = getattr(self, f"{prefix}_mean") or (0.0,) * dim
            std = getattr(self, f"{prefix}_std") or (1.0,) * dim
            if len(mean) != dim or len(std) != dim:
                raise InputError(f"{prefix}_mean/{prefix}_std must have {prefix}_dim={dim} entries, "
                                 f"got {len(mean)} and {len(std)}")
            object.__setattr__(self, f"{prefix}_mean", mean)
            object.__setattr__(self, f"{prefix}_std", std)
            names = getattr(self, f"{prefix}_names")
            if names and len(names) != dim:
                raise InputError(f"{prefix}_names must have {prefix}_dim={dim} entries, got {list(names)}")
        if self.background_init is not None and not self.background_init < 1.0:
            raise InputError(f"background_init must be in (0, 1) or None, got {self.background_init!r}")
        if not self.latent_channels:  # no inference network: its settings describe nothing this model builds, and
            # kept at their defaults they let two configs of the same network compare equal (a checkpoint of
            # a release with other defaults resumes)
            for name in ("latent_tower", "posterior_frames", "latent_min_logvar"):
                object.__setattr__(self, name, self.__dataclass_fields__[name].default)
        for name, suffix in (("latent_time_variant", "tv"), ("latent_global", "global"), ("latent_batch_norm", "bn"),
                             ("latent_heads", "heads")):
            if getattr(self, name) and not self.latent_channels:
                raise InputError(f"{name} ('{suffix}') needs a latent: set latent_channels (or name 'sv2p')")
        if self.latent_channels and self.kind == "copy":
            raise InputError("the copy baseline has no trunk to take a latent")
        if self.latent_channels and self.posterior_frames <= self.context_frames:
            raise InputError(f"posterior_frames={self.posterior_frames} must be above context_frames="
                             f"{self.context_frames}: the inference network reads the future")
        if self.drop_last_transform and self.kind not in ("cdna", "stp"):
            raise InputError(f"drop_last_transform ('faithful') applies to cdna and stp, not kind={self.kind!r}")

    @classmethod
    def for_name(cls, name: str, preset: str = "paper", **overrides: Any) -> "ModelConfig":
        """Build the config of a named model, e.g. ``cdna``, ``dna-noaction``, ``stp-faithful``."""
        kind, *suffixes = name.lower().split("-")
        for what, value, choices in (("model", kind, KINDS), ("preset", preset, tuple(PRESETS))):
            if value not in choices:
                raise InputError(f"unknown {what} {value!r}; choose from {list(choices)}")
        options: dict[str, Any] = {"kind": kind, "preset": preset, "lstm_sizes": PRESETS[preset],
                                   "generate_pixels": kind != "dna"}
        for suffix in suffixes:
            if suffix not in NAME_SUFFIXES:
                raise InputError(f"unknown model name suffix {suffix!r} in model={name!r}; "
                                 f"choose from {sorted(NAME_SUFFIXES)}")
            options.update(NAME_SUFFIXES[suffix])
        options.update(overrides)
        return cls(**options)

    @property
    def name(self) -> str:
        """The canonical model name that ``for_name`` parses back."""
        parts = [self.kind]
        if not self.skips:
            parts.append("noskip")
        if not self.use_state:
            parts.append("noaction")
        if self.drop_last_transform:
            parts.append("faithful")
        if self.kind == "dna" and self.generate_pixels:
            parts.append("gen")
        if self.kind in ("cdna", "stp") and not self.generate_pixels:
            parts.append("nogen")
        if self.upsample == "transposed":
            parts.append("deconv")
        if self.latent_channels:
            parts.append("sv2p")
        if self.latent_time_variant:
            parts.append("tv")
        if self.latent_global:
            parts.append("global")
        if self.latent_batch_norm:
            parts.append("bn")
        if self.latent_heads:
            parts.append("heads")
        return "-".join(parts)

    @property
    def stochastic(self) -> bool:
        return self.latent_channels > 0

    @property
    def latent_side(self) -> int:
        """The latent's side: the trunk's 1/8 map, or 1 where one vector stands for the whole image."""
        return 1 if self.latent_global else self.image_size // 8

    @property
    def latent_steps(self) -> int:
        """Latents the inference network gives a training sequence: one, or one per predicted step."""
        return self.posterior_frames - self.context_frames if self.latent_time_variant else 1

    @property
    def is_advection(self) -> bool:
        return self.kind in ("cdna", "dna", "stp")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ModelConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"unknown model config field(s) {unknown}")
        return typed_json.load(cls, {**ADDED_FIELDS, **data}, "model config")

    @classmethod
    def from_json(cls, text: str) -> "ModelConfig":
        data = typed_json.parse(text, "model config", max_bytes=MAX_CONFIG_BYTES, max_depth=4)
        if not isinstance(data, dict):
            raise InputError(f"model config must be a JSON object, got {type(data).__name__}")
        return cls.from_dict(data)


@dataclass(frozen=True)
class ModelChoice:
    """A named model of a preset, fresh weights (``vidpred info``, ``bench``)."""

    model: str = option("cdna", f"one of {list(KINDS)}, optionally with suffixes -noskip, -noaction, -faithful, "
                                "-gen/-nogen, -sv2p (stochastic), -tv (e.g. dna-noaction, cdna-sv2p)")
    preset: str = option("paper", "channel widths", choices=tuple(sorted(PRESETS)))

    def __post_init__(self) -> None:
        check(self)

    def config(self, **overrides: Any) -> ModelConfig:
        return ModelConfig.for_name(self.model, self.preset, **overrides)
