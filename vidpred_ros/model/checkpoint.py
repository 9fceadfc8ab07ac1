"""Checkpoint files: safetensors weights with the model config as JSON in the header.

Loading never unpickles or executes anything, and the file alone rebuilds the
model. Writes are atomic: a temporary file in the same folder, then a rename.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from vidpred_ros.errors import InputError
from vidpred_ros.fileio import atomic_write
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.device import for_inference
from vidpred_ros.model.network import Predictor, build_model

#: How safetensors names the dtypes a model's state dict holds.
SAFETENSORS_DTYPES = {torch.float32: "F32", torch.float16: "F16", torch.bfloat16: "BF16", torch.float64: "F64",
                      torch.int64: "I64", torch.int32: "I32", torch.uint8: "U8", torch.bool: "BOOL"}
CONFIG_KEY = "vidpred_config"
FORMAT_KEY = "vidpred_format"
FORMAT_VERSION = "1"
#: Each convolution's calibrated input range, {layer: [low, high]} as JSON (``model/int8.py``).
INT8_KEY = "vidpred_int8_ranges"


def save_checkpoint(path: str | Path, model: Predictor, extra: dict[str, str] | None = None) -> None:
    """Write the model's weights and config (and its int8 calibration, where it has one); ``extra`` adds
    string metadata (e.g. the training step)."""
    tensors = {name: t.detach().contiguous().cpu() for name, t in model.state_dict().items()}
    metadata = {CONFIG_KEY: model.config.to_json(), FORMAT_KEY: FORMAT_VERSION, **(extra or {})}
    if model.int8_ranges is not None:
        metadata[INT8_KEY] = json.dumps({name: list(span) for name, span in sorted(model.int8_ranges.items())})
    atomic_write(Path(path), lambda tmp: save_file(tensors, str(tmp), metadata=metadata))


def read_metadata(path: str | Path) -> dict[str, str]:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"checkpoint {path} does not exist")
    try:
        with safe_open(str(path), framework="pt") as handle:
            return dict(handle.metadata() or {})
    except (SafetensorError, OSError, ValueError) as error:
        raise InputError(f"checkpoint {path} is not a readable safetensors file: {error}") from error


def load_model(path: str | Path, device: str | torch.device = "cpu", precision: str = "fp32") -> Predictor:
    """Rebuild the model a checkpoint describes and load its weights, in eval mode, ready to run at
    ``precision`` (``device.for_inference``: bf16 and int8 where the hardware has them, with a warning and
    fp32 elsewhere; int8 from the checkpoint's calibration). Run bf16 under ``device.autocast``.

    Nothing is allocated before the header is checked: the config against its schema and bounds, and
    the shapes and dtypes the file declares against those the config needs (computed on PyTorch's meta
    device, which allocates no memory). Weights that are not all finite are refused.
    """
    metadata = read_metadata(path)
    if CONFIG_KEY not in metadata:
        raise InputError(f"checkpoint {path} has no '{CONFIG_KEY}' entry in its header")
    try:
        config = ModelConfig.from_json(metadata[CONFIG_KEY])
    except InputError as error:
        raise InputError(f"checkpoint {path}: {error}") from error
    with torch.device("meta"):
        expected = {name: (tuple(t.shape), SAFETENSORS_DTYPES[t.dtype])
                    for name, t in build_model(config).state_dict().items()}
    with safe_open(str(path), framework="pt") as handle:
        declared = {name: (tuple(handle.get_slice(name).get_shape()), handle.get_slice(name).get_dtype())
                    for name in handle.keys()}
    missing, unexpected = sorted(set(expected) - set(declared)), sorted(set(declared) - set(expected))
    if missing or unexpected:
        raise InputError(f"checkpoint {path} does not match its config: missing {missing[:5]}, "
                         f"unexpected {unexpected[:5]}")
    for name, (shape, dtype) in declared.items():
        if shape != expected[name][0]:
            raise InputError(f"checkpoint {path}: tensor {name} has shape {shape}, the config needs "
                             f"{expected[name][0]}")
        if dtype != expected[name][1]:
            raise InputError(f"checkpoint {path}: tensor {name} is {dtype}, the model's weights are "
                             f"{expected[name][1]} (a file of another precision is not this format)")
    tensors = load_file(str(path))
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise InputError(f"checkpoint {path}: tensor {name} holds non-finite values (NaN or inf)")
    model = build_model(config)
    model.load_state_dict(tensors)
    model.int8_ranges = _int8_ranges(path, metadata)
    return for_inference(model, torch.device(device), precision, lambda text: warnings.warn(text, stacklevel=2))[0]


def _int8_ranges(path: str | Path, metadata: dict[str, str]) -> dict[str, tuple[float, float]] | None:
    if INT8_KEY not in metadata:
        return None
    try:
        ranges = json.loads(metadata[INT8_KEY])
        checked = {str(name): (float(low), float(high)) for name, (low, high) in ranges.items()}
    except (ValueError, TypeError, AttributeError) as error:
        raise InputError(f"checkpoint {path}: '{INT8_KEY}' is not {{layer: [low, high]}} JSON: {error}") from None
    for name, (low, high) in checked.items():
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise InputError(f"checkpoint {path}: '{INT8_KEY}' gives layer {name} the range [{low}, {high}]")
    return checked
