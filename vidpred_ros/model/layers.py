"""Building blocks of the trunk, with the original code's initialisation and norm."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

#: tf.contrib.layers.layer_norm's epsilon in the original code.
NORM_EPS = 1e-12

LSTMState = tuple[torch.Tensor, torch.Tensor]


def memory_format(x: torch.Tensor) -> torch.memory_format:
    """channels_last where ``x`` is laid out so (the layout oneDNN's CPU convolutions run fastest in:
    ``Predictor.lay_out_for``), else contiguous: the layer outputs keep the input's layout."""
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


class GateConv(nn.Conv2d):
    """The ConvLSTM's one convolution over concat(x, h) to its four gates (i, j, f, o), its weight and bias
    the original code's. At call time the forget bias joins the bias and the candidate's (j) rows are
    doubled, so that one sigmoid over all four gates also gives tanh(j) = 2 sigmoid(2 j) - 1: PyTorch's
    CPU tanh costs several times its sigmoid, and a channel slice in channels last is a strided pass."""

    def __init__(self, in_channels: int, channels: int, kernel_size: int, forget_bias: float):
        super().__init__(in_channels + channels, 4 * channels, kernel_size, padding=kernel_size // 2)
        offset, scale = torch.zeros(4 * channels), torch.ones(4 * channels)
        offset[2 * channels:3 * channels] = forget_bias
        scale[channels:2 * channels] = 2.0
        self.register_buffer("forget_offset", offset, persistent=False)
        self.register_buffer("gate_scale", scale, persistent=False)

    def effective(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The weight and bias the convolution runs with (a few kB: cheap beside the convolution)."""
        return self.weight * self.gate_scale[:, None, None, None], self.bias * self.gate_scale + self.forget_offset

    def forward(self, joined: torch.Tensor) -> torch.Tensor:
        return self._conv_forward(joined, *self.effective())


class ConvLSTMCell(nn.Module):
    """Convolutional LSTM of the original code: one conv over concat(x, h), forget bias +1.

    ``c' = c * sigmoid(f + 1) + sigmoid(i) * tanh(j)``, ``h' = tanh(c') * sigmoid(o)``;
    no peepholes; a missing state means zeros.
    """

    def __init__(self, in_channels: int, channels: int, kernel_size: int = 5, forget_bias: float = 1.0):
        super().__init__()
        self.channels = channels
        self.gates = GateConv(in_channels, channels, kernel_size, forget_bias)

    def forward(self, x: torch.Tensor, state: LSTMState | None) -> tuple[torch.Tensor, LSTMState]:
        layout = memory_format(x)
        if state is None:
            zeros = x.new_zeros(x.shape[0], self.channels, x.shape[2], x.shape[3]).contiguous(memory_format=layout)
            state = (zeros, zeros)
        hidden, cell = state
        gates = self.gates(torch.cat([x, hidden], dim=1).contiguous(memory_format=layout))  # a no-op unless mixed
        # Few passes over memory (these element-wise ops, not the FLOPs, are what cost beside the
        # convolution): one in-place sigmoid, contiguous in either layout, gives every gate and, j's rows
        # being doubled (GateConv), tanh(j) = 2 s_j - 1; tanh(c') = 2 sigmoid(2 c') - 1 likewise.
        i, j, f, o = gates.sigmoid_().chunk(4, dim=1)
        cell = torch.addcmul(cell * f - i, i, j, value=2.0)
        hidden = torch.addcmul(-o, torch.sigmoid(cell * 2.0), o, value=2.0)
        return hidden, (hidden, cell)


#: Row i of a 3x3 kernel applied after nearest-neighbour x2 reaches input row p - 1, p or p + 1 of an
#: output row 2p + a; as a 4-tap stride-2 transposed kernel (taps 0..3, see ResizeConv) the weights add.
_PHASES = torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


class ResizeConv(nn.Module):
    """Nearest-neighbour x2, then a 3x3 convolution: every output pixel gets the same nine taps, so no
    parity pattern is built in (unlike the 2016 code's 3x3 stride-2 transposed convolution).

    Computed without the upsampled intermediate, as one 4x4 stride-2 transposed convolution whose taps
    are sums of the 3x3 weights (output row 2p takes input row p - 1 with row 0 of the kernel and p with
    rows 1 + 2; row 2p + 1 takes p with rows 0 + 1 and p + 1 with row 2): fewer multiply-adds, no
    intermediate, and PyTorch's own kernel. The parameter stays the 3x3 kernel. (docs/benchmarks.md
    has the timings, and those of the per-phase alternative.)
    """

    def __init__(self, channels: int, bias: bool = True):
        super().__init__()
        self.conv = nn.Conv2d(channels, channels, 3, padding=1, bias=bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        phases = _PHASES.to(self.conv.weight.device, self.conv.weight.dtype)
        kernel = torch.einsum("ai,bj,ocij->coab", phases, phases, self.conv.weight)
        return F.conv_transpose2d(x, kernel.to(x.dtype).contiguous(memory_format=memory_format(x)),
                                  None if self.conv.bias is None else self.conv.bias.to(x.dtype), stride=2, padding=1)


def upsample(channels: int, mode: str, bias: bool = True) -> nn.Module:
    """A layer that doubles H and W keeping the channel count: ``resize`` or the 2016 code's
    ``transposed`` 3x3 stride-2 convolution ("SAME")."""
    if mode == "transposed":
        return nn.ConvTranspose2d(channels, channels, 3, stride=2, padding=1, output_padding=1, bias=bias)
    return ResizeConv(channels, bias)
