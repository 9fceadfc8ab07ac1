"""Building blocks of the trunk, with the original code's initialisation and norm."""

from __future__ import annotations

import torch
from torch import nn

#: tf.contrib.layers.layer_norm's epsilon in the original code.
NORM_EPS = 1e-12

LSTMState = tuple[torch.Tensor, torch.Tensor]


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

    def forward(self, x: torch.Tensor, state: LSTMState | None) -> tuple[torch.Tensor, LSTMState]:
        if state is None:
            zeros = x.new_zeros(x.shape[0], self.channels, x.shape[2], x.shape[3])
            state = (zeros, zeros)
        hidden, cell = state
        i, j, f, o = self.gates(torch.cat([x, hidden], dim=1)).chunk(4, dim=1)
        cell = cell * torch.sigmoid(f + self.forget_bias) + torch.sigmoid(i) * torch.tanh(j)
        hidden = torch.tanh(cell) * torch.sigmoid(o)
        return hidden, (hidden, cell)


def upsample(channels: int, bias: bool = True) -> nn.ConvTranspose2d:
    """3x3 stride-2 transposed conv that doubles H and W ("SAME"), keeping the channel count."""
    return nn.ConvTranspose2d(channels, channels, 3, stride=2, padding=1, output_padding=1, bias=bias)
