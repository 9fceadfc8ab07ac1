"""Analytic cost of a model: parameters and multiply-accumulates per predicted frame.

The count is read off the layer shapes of one real step (forward hooks on every
conv and linear layer) plus the pixel transforms, so it follows any config
without a hand-kept table. Element-wise work (gates, norms, softmax) is left out:
it is a few percent and memory-bound.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from vidpred_ros.model.layers import ConvLSTMCell, ResizeConv
from vidpred_ros.model.network import Predictor, VideoPredictor

#: Layers below the action input (``VideoPredictor._encode``): the part of a step
#: that a shared image runs once for all candidates.
ENCODER_LAYERS = ("enc0", "lstm1", "lstm2", "enc1", "lstm3", "lstm4", "enc2")


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def _layer_macs(layer: nn.Module, inputs: tuple[torch.Tensor, ...], output: torch.Tensor) -> int:
    if isinstance(layer, ResizeConv):  # computed as a 4x4 stride-2 transposed convolution
        return inputs[0].numel() * layer.conv.out_channels * 16
    if isinstance(layer, ConvLSTMCell):  # its gates' convolution (called functionally, with the forget bias)
        kh, kw = layer.gates.kernel_size
        return output[0].numel() * 4 * layer.gates.in_channels * kh * kw
    if isinstance(layer, nn.Conv2d):
        kh, kw = layer.kernel_size
        return output.numel() * (layer.in_channels // layer.groups) * kh * kw
    if isinstance(layer, nn.ConvTranspose2d):
        kh, kw = layer.kernel_size
        return inputs[0].numel() * layer.out_channels * kh * kw
    if isinstance(layer, nn.Linear):
        return output.numel() * layer.in_features
    return 0


def _transform_macs(model: VideoPredictor) -> int:
    """Multiply-accumulates of applying the predicted transforms and compositing, per frame."""
    config = model.config
    pixels = config.image_size ** 2 * config.image_channels
    k2 = config.kernel_size ** 2
    per_kind = {"cdna": config.num_transforms * k2, "dna": k2, "stp": config.num_transforms * 4}
    return pixels * (per_kind.get(config.kind, 0) + model.num_masks)


def macs_per_frame(model: Predictor) -> dict[str, int]:
    """MACs of one predicted frame for one sample, by layer and in total."""
    if not isinstance(model, VideoPredictor):
        return {"total": 0}
    config = model.config
    by_layer: dict[str, int] = {}
    hooks = []
    for name, layer in model.named_modules():
        if isinstance(layer, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear, ResizeConv, ConvLSTMCell)) and \
                not name.endswith((".conv", ".gates")):
            name = f"{name}.gates" if isinstance(layer, ConvLSTMCell) else name

            def hook(layer, inputs, output, name=name):
                by_layer[name] = by_layer.get(name, 0) + _layer_macs(layer, inputs, output)
            hooks.append(layer.register_forward_hook(hook))
    try:
        size = config.image_size
        with torch.no_grad():
            image = torch.zeros(1, config.image_channels, size, size)
            state = torch.zeros(1, config.state_dim)
            action = torch.zeros(1, config.action_dim)
            model._step(image, state, action, [None] * 7)
    finally:
        for handle in hooks:
            handle.remove()
    by_layer["transforms"] = _transform_macs(model)
    by_layer["total"] = sum(by_layer.values())
    return by_layer


def model_info(model: Predictor) -> dict[str, Any]:
    """What ``vidpred info`` prints: parameters and analytic cost per predicted frame."""
    macs = macs_per_frame(model)
    lstm = sum(v for k, v in macs.items() if k.startswith("lstm"))
    return {
        "model": model.config.name,
        "preset": model.config.preset,
        "image_size": model.config.image_size,
        "parameters": count_parameters(model),
        # Stochastic (SV2P): latent channels at 1/8 of the side, one latent per sequence or per step.
        "stochastic": model.config.stochastic,
        "latent": ("per step" if model.config.latent_time_variant else "per sequence") if model.config.stochastic
        else None,
        "macs_per_frame": macs["total"],
        "gflop_per_frame": 2 * macs["total"] / 1e9,
        "convlstm_share": lstm / macs["total"] if macs["total"] else 0.0,
        "macs_by_layer": {k: v for k, v in macs.items() if k != "total"},
    }
