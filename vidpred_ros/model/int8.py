"""int8 inference on CPUs that multiply int8 natively (VNNI or AMX): the convolutions in int8, the rest fp32.

The convolutions are nearly all of a rollout's multiply-adds (docs/benchmarks.md), and VNNI multiplies int8
at four times the fp32 rate. Each one runs as oneDNN's quantized convolution (``torch.ops.onednn``, the
kernels PyTorch's own x86 quantization lowers to), with fp32 out, so everything between them (the LSTM
gates, the norms, the transforms and masks) stays as it is:

* weights: symmetric int8 per output channel, scaled by each channel's largest magnitude;
* activations: asymmetric uint8 per tensor, over the range ``calibrate`` saw on recorded pushes.

The calibrated ranges are small (two numbers per convolution) and travel in the checkpoint's header
(``checkpoint.INT8_KEY``), so a node quantizes a calibrated checkpoint without any data. These are the
operators PyTorch's PT2E flow with ``X86InductorQuantizer`` would produce; calling them directly keeps the
model eager (no export, no compile) and the quantization a few lines that a reader can check.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch
from torch import nn

from vidpred_ros.errors import InputError
from vidpred_ros.model.layers import GateConv

#: uint8 activations: the zero point sits where the calibrated range puts 0.
ACTIVATION_LEVELS = 255
WEIGHT_LEVELS = 127


def has_vnni() -> bool:
    """Whether this CPU multiplies int8 with VNNI or AMX (32-bit sums)."""
    cpu = getattr(torch, "cpu", None)
    return any(getattr(cpu, probe, lambda: False)() for probe in ("_is_vnni_supported", "_is_amx_tile_supported"))


def activation_levels() -> int:
    """The uint8 levels activations use here. Without VNNI, oneDNN multiplies uint8 by int8 with AVX2's
    vpmaddubsw, whose pairwise sums saturate at int16 (255 * 127 * 2 > 32767) and spoil results; 7-bit
    activations cannot saturate (PyTorch's x86 quantization uses them there too: ``reduce_range``)."""
    return ACTIVATION_LEVELS if has_vnni() else ACTIVATION_LEVELS // 2


Ranges = dict[str, tuple[float, float]]

#: The layers ``quantize`` replaces: exact types, so a subclass with its own forward is never taken for one.
CONVOLUTIONS = (nn.Conv2d, GateConv)


def calibrate(model: nn.Module, run: Callable[[nn.Module], None]) -> Ranges:
    """The range of every convolution's input while ``run(model)`` runs the model (on recorded pushes), by
    module name. Only convolutions that are called get a range; those are the ones ``quantize`` replaces."""
    seen: dict[str, list[float]] = {}

    def record(name: str) -> Callable:
        def hook(module: nn.Module, inputs: tuple[torch.Tensor, ...]) -> None:
            low, high = (float(v) for v in torch.aminmax(inputs[0].detach().float()))
            old = seen.setdefault(name, [low, high])
            old[0], old[1] = min(old[0], low), max(old[1], high)
        return hook

    handles = [module.register_forward_pre_hook(record(name)) for name, module in model.named_modules()
               if type(module) in CONVOLUTIONS]
    try:
        with torch.no_grad():
            run(model)
    finally:
        for handle in handles:
            handle.remove()
    if not seen:
        raise InputError("calibration saw no convolution run: the model has none, or run() did not call it")
    return {name: (low, high) for name, (low, high) in seen.items()}


class Int8Conv2d(nn.Module):
    """A Conv2d (or the ConvLSTM's gate convolution, with what it adds at call time) as oneDNN's int8
    convolution with fp32 out.

    Built once from the float layer, whose weights it freezes: the float weight and bias stay as parameters
    under their names (the state dict, and a checkpoint saved from it, are the float model's).
    """

    def __init__(self, conv: nn.Conv2d, low: float, high: float):
        super().__init__()
        if conv.groups != 1 or conv.padding_mode != "zeros" or isinstance(conv.padding, str):
            raise InputError(f"int8: cannot quantize a convolution with groups={conv.groups}, "
                             f"padding={conv.padding!r}, padding_mode={conv.padding_mode!r}")
        self.weight, self.bias = conv.weight, conv.bias
        for weight in (self.weight, self.bias):
            if weight is not None:
                weight.requires_grad_(False)
        self.stride, self.padding, self.dilation = list(conv.stride), list(conv.padding), list(conv.dilation)
        low, high = min(low, 0.0), max(high, 0.0)  # zero is exact (the padding)
        self.levels = activation_levels()
        self.x_scale = max(high - low, 1e-8) / self.levels
        self.x_zero_point = int(round(-low / self.x_scale))
        weight, bias = conv.effective() if isinstance(conv, GateConv) else (conv.weight, conv.bias)
        weight = weight.detach().float()
        scales = weight.abs().amax(dim=(1, 2, 3)).clamp(min=1e-12) / WEIGHT_LEVELS
        quantized = torch.round(weight / scales[:, None, None, None]).clamp(-WEIGHT_LEVELS, WEIGHT_LEVELS)
        self.register_buffer("w_scales", scales, persistent=False)
        self.register_buffer("w_zero_points", torch.zeros(len(scales), dtype=torch.long), persistent=False)
        self.register_buffer("packed", torch.ops.onednn.qconv_prepack(
            quantized.to(torch.int8).contiguous(memory_format=torch.channels_last), scales, self.x_scale,
            self.x_zero_point, self.stride, self.padding, self.dilation, 1, None), persistent=False)
        self.register_buffer("fused_bias", None if bias is None else bias.detach().float(), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # One pass to uint8 (rounding half to even, as torch.quantize_per_tensor does), then the int8 kernel.
        quantized = (x.float() / self.x_scale).round_().add_(self.x_zero_point).clamp_(0, self.levels)
        quantized = quantized.to(torch.uint8).contiguous(memory_format=torch.channels_last)
        return torch.ops.onednn.qconv2d_pointwise(
            quantized, self.x_scale, self.x_zero_point, self.packed, self.w_scales, self.w_zero_points,
            self.fused_bias, self.stride, self.padding, self.dilation, 1, 1.0, 0, torch.float32, "none", [], "")


def quantize(model: nn.Module, ranges: Ranges) -> nn.Module:
    """A copy of ``model`` whose calibrated convolutions run in int8 (the original is left as it was)."""
    quantized = copy.deepcopy(model).eval()
    modules = dict(quantized.named_modules())
    unknown = sorted(set(ranges) - {name for name, module in modules.items() if type(module) in CONVOLUTIONS})
    if unknown:
        raise InputError(f"int8 ranges name layers this model has no convolution at: {unknown[:5]}")
    for name, (low, high) in ranges.items():
        parent, _, attribute = name.rpartition(".")
        setattr(modules[parent] if parent else quantized, attribute, Int8Conv2d(modules[name], low, high))
    if hasattr(quantized, "lay_out_for"):
        quantized.lay_out_for("int8")
    return quantized
