"""Building blocks of the trunk, with the original code's initialisation and norm."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

#: tf.contrib.layers.layer_norm's epsilon in the original code.
NORM_EPS = 1e-12

LSTMState = tuple[torch.Tensor, torch.Tensor]


def memory_format(x: torch.Tensor) -> torch.memory_format:
    """channels_last where ``x`` is laid out so (the layout oneDNN's CPU convolutions run fastest in, 1.2-1.5x
    for these shapes), else contiguous: the layer outputs keep the input's layout."""
    return torch.channels_last if x.dim() == 4 and not x.is_contiguous() and \
        x.is_contiguous(memory_format=torch.channels_last) else torch.contiguous_format


def layer_norm(channels: int) -> nn.GroupNorm:
    """The original layer norm: per sample over (C, H, W), one gain/bias per channel."""
    return nn.GroupNorm(1, channels, eps=NORM_EPS)


def init_xavier(module: nn.Module) -> None:
    """Xavier-uniform weights and zero biases for every conv and linear layer, as in TF-slim."""
    for layer in module.modules():
        if isinstance(layer, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)):
            nn.init.xavier_uniform_(layer.weight)
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)


class ConvLSTMCell(nn.Module):
    """Convolutional LSTM of the original code: one conv over concat(x, h), forget bias +1.

    ``c' = c * sigmoid(f + 1) + sigmoid(i) * tanh(j)``, ``h' = tanh(c') * sigmoid(o)``;
    no peepholes; a missing state means zeros.
    """

    def __init__(self, in_channels: int, channels: int, kernel_size: int = 5, forget_bias: float = 1.0):
        super().__init__()
        self.channels = channels
        self.forget_bias = forget_bias
        self.gates = nn.Conv2d(in_channels + channels, 4 * channels, kernel_size, padding=kernel_size // 2)
        # The forget bias rides in the convolution's bias, so one sigmoid covers all four gates.
        offset = torch.zeros(4 * channels)
        offset[2 * channels:3 * channels] = forget_bias
        self.register_buffer("forget_offset", offset, persistent=False)

    def forward(self, x: torch.Tensor, state: LSTMState | None) -> tuple[torch.Tensor, LSTMState]:
        layout = memory_format(x)
        if state is None:
            zeros = x.new_zeros(x.shape[0], self.channels, x.shape[2], x.shape[3]).contiguous(memory_format=layout)
            state = (zeros, zeros)
        hidden, cell = state
        joined = torch.cat([x, hidden], dim=1).contiguous(memory_format=layout)  # a no-op unless mixed
        gates = F.conv2d(joined, self.gates.weight, self.gates.bias + self.forget_offset,
                         padding=self.gates.padding)
        # Few passes over memory (these element-wise ops, not the FLOPs, are what cost beside the
        # convolution): tanh(j) first, then every gate's sigmoid in place, contiguous in either layout.
        candidate = torch.tanh(gates[:, self.channels:2 * self.channels])
        i, _, f, o = gates.sigmoid_().chunk(4, dim=1)
        cell = torch.addcmul(cell * f, i, candidate)
        hidden = torch.tanh(cell) * o
        return hidden, (hidden, cell)


#: Which rows i of a 3x3 kernel applied after nearest-neighbour x2 reach the two input rows an output row
#: 2p + a sees (a = 0: rows p - 1 and p; a = 1: p and p + 1): _TAPS[a, tap, i] (see ResizeConv).
_TAPS = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]], [[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])


class ResizeConv(nn.Module):
    """Nearest-neighbour x2, then a 3x3 convolution: every output pixel gets the same nine taps, so no
    parity pattern is built in (unlike the 2016 code's 3x3 stride-2 transposed convolution).

    Computed without the upsampled intermediate, as 2x2 convolutions at the input's size, one per
    output phase (stacked as one convolution's outputs), interleaved into one buffer: output row 2p
    takes input row p - 1 with row 0 of the kernel and p with rows 1 + 2; row 2p + 1 takes p with
    rows 0 + 1 and p + 1 with row 2 (and so for columns). 2.25x fewer multiply-adds than upsampling
    first; on a CPU 1.5x faster than the same function as one 4x4 stride-2 transposed convolution
    (oneDNN's forward convolutions are its fastest). The parameter stays the 3x3 kernel.
    """

    def __init__(self, channels: int, bias: bool = True):
        super().__init__()
        self.conv = nn.Conv2d(channels, channels, 3, padding=1, bias=bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        taps = _TAPS.to(self.conv.weight.device, self.conv.weight.dtype)
        channels, h, w = x.shape[1:]
        # The four phases' 2x2 kernels stacked as one convolution's outputs, phase (a, b) in block 2a + b;
        # over the input padded by one, phase (a, b)'s output (p, q) sits at (p + a, q + b).
        kernels = torch.einsum("aui,bvj,ocij->abocuv", taps, taps, self.conv.weight).reshape(4 * channels, -1, 2, 2)
        bias = None if self.conv.bias is None else self.conv.bias.repeat(4).to(x.dtype)
        stacked = F.conv2d(x, kernels.to(x.dtype), bias, padding=1).unflatten(1, (2, 2, channels))
        return interleave(x, [[stacked[:, a, b, :, a:a + h, b:b + w] for b in (0, 1)] for a in (0, 1)])


def interleave(x: torch.Tensor, phases: list[list[torch.Tensor]]) -> torch.Tensor:
    """Output pixel (2p + a, 2q + b) from phases[a][b] (n, C, h, w), in ``x``'s layout: one buffer, each
    phase written once (how both upsampling layers run their stride-2 work as forward convolutions)."""
    n, channels, h, w = phases[0][0].shape
    channels_last = memory_format(x) == torch.channels_last
    # The output's memory, phases interleaved: (n, C, h, 2, w, 2), or (n, h, 2, w, 2, C) channels last.
    out = x.new_empty((n, h, 2, w, 2, channels) if channels_last else (n, channels, h, 2, w, 2))
    for a in (0, 1):
        for b in (0, 1):
            if channels_last:
                out[:, :, a, :, b] = phases[a][b].permute(0, 2, 3, 1)
            else:
                out[:, :, :, a, :, b] = phases[a][b]
    if channels_last:
        return out.view(n, 2 * h, 2 * w, channels).permute(0, 3, 1, 2)
    return out.view(n, channels, 2 * h, 2 * w)


class ParityTransposed(nn.ConvTranspose2d):
    """The 2016 code's 3x3 stride-2 transposed convolution ("SAME", output padding 1), computed as four
    forward convolutions, one per output parity: pixel (2p, 2q) takes input (p, q) through the kernel's
    centre; odd rows (columns) take rows p and p + 1 through kernel rows 2 and 0. The same function and
    parameters as ``nn.ConvTranspose2d``; on a CPU in channels-last memory PyTorch's own runs off oneDNN."""

    def __init__(self, channels: int, bias: bool = True):
        super().__init__(channels, channels, 3, stride=2, padding=1, output_padding=1, bias=bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        kernel = self.weight.transpose(0, 1).to(x.dtype)  # (out, in, 3, 3), for correlations
        bias = None if self.bias is None else self.bias.to(x.dtype)
        h, w = x.shape[2:]
        # Per parity: the kernel taps, and the padding whose output, from the offset on, lines up with
        # input rows p (and p + 1): even rows read the centre tap, odd rows taps 2 and 0 (padding 1, offset 1).
        taps, padding = ([1], [2, 0]), (0, 1)
        phases = [[F.conv2d(x, kernel[:, :, taps[a]][:, :, :, taps[b]], bias, padding=(padding[a], padding[b]))
                   [:, :, a:a + h, b:b + w] for b in (0, 1)] for a in (0, 1)]
        return interleave(x, phases)


def upsample(channels: int, mode: str, bias: bool = True) -> nn.Module:
    """A layer that doubles H and W keeping the channel count: ``resize`` or the 2016 code's
    ``transposed`` 3x3 stride-2 convolution ("SAME")."""
    if mode == "transposed":
        return ParityTransposed(channels, bias)
    return ResizeConv(channels, bias)
