"""Checkpoint files: safetensors weights with the model config as JSON in the header.

Loading never unpickles or executes anything, and the file alone rebuilds the
model. Writes are atomic: a temporary file in the same folder, then a rename.
"""

from __future__ import annotations

from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from vidpred_ros.errors import InputError
from vidpred_ros.fileio import atomic_write
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import Predictor, build_model

CONFIG_KEY = "vidpred_config"
FORMAT_KEY = "vidpred_format"
FORMAT_VERSION = "1"


def save_checkpoint(path: str | Path, model: Predictor, extra: dict[str, str] | None = None) -> None:
    """Write the model's weights and config; ``extra`` adds string metadata (e.g. the training step)."""
    tensors = {name: t.detach().contiguous().cpu() for name, t in model.state_dict().items()}
    metadata = {CONFIG_KEY: model.config.to_json(), FORMAT_KEY: FORMAT_VERSION, **(extra or {})}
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


def load_model(path: str | Path, device: str | torch.device = "cpu") -> Predictor:
    """Rebuild the model a checkpoint describes and load its weights, in eval mode."""
    metadata = read_metadata(path)
    if CONFIG_KEY not in metadata:
        raise InputError(f"checkpoint {path} has no '{CONFIG_KEY}' entry in its header")
    try:
        config = ModelConfig.from_json(metadata[CONFIG_KEY])
    except InputError as error:
        raise InputError(f"checkpoint {path}: {error}") from error
    model = build_model(config)
    tensors = load_file(str(path))
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise InputError(f"checkpoint {path} does not match its config: missing {missing[:5]}, "
                         f"unexpected {unexpected[:5]}")
    for name, tensor in tensors.items():
        if tensor.shape != expected[name].shape:
            raise InputError(f"checkpoint {path}: tensor {name} has shape {tuple(tensor.shape)}, "
                             f"the config needs {tuple(expected[name].shape)}")
    model.load_state_dict(tensors)
    return model.to(device).eval()
