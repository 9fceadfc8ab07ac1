"""Model configuration: everything needed to rebuild a model from its weights alone.

A ``ModelConfig`` travels inside every checkpoint (as JSON in the safetensors
header), so a checkpoint file is self-describing. Model names such as
``cdna-noskip`` are parsed here, once, for the CLI, the configs and the node.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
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
}

#: How the decoder doubles its resolution: "resize" (nearest-neighbour x2, then a 3x3 convolution) or
#: "transposed" (the 2016 code's 3x3 stride-2 transposed convolutions, whose output pixels get 1, 2, 2
#: or 4 taps by parity and print a checkerboard into the 1x1 mask heads).
UPSAMPLING = ("resize", "transposed")

#: Upper bounds of the integer settings: a checkpoint header or config asking for more is refused before
#: anything is allocated (an image of 32768 pixels a side would ask for hundreds of GB).
LIMITS = {"image_size": 512, "image_channels": 4, "state_dim": 256, "action_dim": 256, "num_transforms": 64,
          "kernel_size": 15, "stp_hidden": 4096, "context_frames": 32}
MAX_WIDTH = 1024
#: A model config is a flat object of a few dozen fields: a header far larger is not one.
MAX_CONFIG_BYTES = 64 * 1024

#: Fields that checkpoints written before they existed lack, with the value that describes those models.
ADDED_FIELDS = {"upsample": "transposed", "background_init": None}

@dataclass(frozen=True)
class ModelConfig:
    """Architecture and input conventions of one model.

    ``state_mean``/``state_std`` and ``action_mean``/``action_std`` normalise the
    robot vectors inside the model, so callers always pass physical units.
    """

    kind: str = "cdna"
    preset: str = "paper"
    image_size: int = 64
    image_channels: int = 3
    state_dim: int = 5
    action_dim: int = 5
    context_frames: int = 2
    lstm_sizes: tuple[int, ...] = PRESETS["paper"]
    num_transforms: int = 10
    kernel_size: int = 5
    stp_hidden: int = 100
    use_state: bool = True
    skips: bool = True
    #: Composite a generated image too. The paper says all models may; the
    #: original DNA code had none, so DNA defaults to False (see ``for_name``).
    generate_pixels: bool = True
    #: The 2016 code zipped 11 candidate images with 10 masks and silently
    #: dropped the last transform ("faithful"); False uses all ("fixed").
    drop_last_transform: bool = False
    upsample: str = "resize"
    #: The background mask's initial weight (the mask head's bias); None: a zero bias, the 2016 code's
    #: uniform start. Copying a static pixel through the background or through an identity kernel gives
    #: the same image, so training hardly moves the split between the two from where it starts.
    background_init: float | None = 0.9
    frame_rate_hz: float = 10.0
    state_mean: tuple[float, ...] = field(default=())
    state_std: tuple[float, ...] = field(default=())
    action_mean: tuple[float, ...] = field(default=())
    action_std: tuple[float, ...] = field(default=())
    #: The vector layouts the model was trained on (``data.vectors``); empty where unknown. A node
    #: refuses a robot mapping whose layout differs.
    state_names: tuple[str, ...] = field(default=())
    action_names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        _check_choice("kind", self.kind, KINDS)
        for name, high in LIMITS.items():
            _check_positive_int(name, getattr(self, name), high)
        if self.image_size % 8:
            raise InputError(f"image_size must be a multiple of 8 (three stride-2 stages), got {self.image_size}")
        if self.kernel_size % 2 == 0:
            raise InputError(f"kernel_size must be odd, got {self.kernel_size}")
        sizes = self.lstm_sizes
        if not isinstance(sizes, (tuple, list)) or len(sizes) != 7:
            raise InputError(f"lstm_sizes must be 7 positive widths, got {sizes!r:.60}")
        for width in sizes:
            _check_positive_int("lstm_sizes", width, MAX_WIDTH)
        object.__setattr__(self, "lstm_sizes", tuple(int(s) for s in sizes))
        if isinstance(self.frame_rate_hz, bool) or not isinstance(self.frame_rate_hz, (int, float)) or \
                not 0 < self.frame_rate_hz <= 1000:
            raise InputError(f"frame_rate_hz must be in (0, 1000], got {self.frame_rate_hz!r}")
        for name in ("use_state", "skips", "generate_pixels", "drop_last_transform"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be true or false, got {getattr(self, name)!r:.40}")
        for prefix, dim in (("state", self.state_dim), ("action", self.action_dim)):
            mean = tuple(float(v) for v in getattr(self, f"{prefix}_mean") or (0.0,) * dim)
            std = tuple(float(v) for v in getattr(self, f"{prefix}_std") or (1.0,) * dim)
            if len(mean) != dim or len(std) != dim:
                raise InputError(f"{prefix}_mean/{prefix}_std must have {prefix}_dim={dim} entries, "
                                 f"got {len(mean)} and {len(std)}")
            if any(not s > 0 for s in std):
                raise InputError(f"{prefix}_std must be positive, got {std}")
            object.__setattr__(self, f"{prefix}_mean", mean)
            object.__setattr__(self, f"{prefix}_std", std)
        for prefix, dim in (("state", self.state_dim), ("action", self.action_dim)):
            names = tuple(str(n) for n in getattr(self, f"{prefix}_names"))
            if names and len(names) != dim:
                raise InputError(f"{prefix}_names must have {prefix}_dim={dim} entries, got {list(names)}")
            object.__setattr__(self, f"{prefix}_names", names)
        _check_choice("upsample", self.upsample, UPSAMPLING)
        if self.background_init is not None and not 0.0 < self.background_init < 1.0:
            raise InputError(f"background_init must be in (0, 1) or None, got {self.background_init!r}")
        if self.drop_last_transform and self.kind not in ("cdna", "stp"):
            raise InputError(f"drop_last_transform ('faithful') applies to cdna and stp, not kind={self.kind!r}")

    @classmethod
    def for_name(cls, name: str, preset: str = "paper", **overrides: Any) -> "ModelConfig":
        """Build the config of a named model, e.g. ``cdna``, ``dna-noaction``, ``stp-faithful``."""
        kind, *suffixes = name.lower().split("-")
        _check_choice("model", kind, KINDS)
        _check_choice("preset", preset, tuple(PRESETS))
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
        return "-".join(parts)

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
                                "-gen/-nogen (e.g. dna-noaction)")
    preset: str = option("paper", "channel widths", choices=tuple(sorted(PRESETS)))

    def __post_init__(self) -> None:
        check(self)

    def config(self, **overrides: Any) -> ModelConfig:
        return ModelConfig.for_name(self.model, self.preset, **overrides)


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise InputError(f"unknown {name} {value!r}; choose from {list(choices)}")


def _check_positive_int(name: str, value: Any, high: int | None = None) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise InputError(f"{name} must be a positive integer, got {value!r:.60}")
    if high is not None and value > high:
        raise InputError(f"{name} must be at most {high}, got {value}")
