"""The same network written the straightforward way: the reference the model is tested and timed against.

Standard modules only: a textbook ConvLSTM cell, one loop over every step of
every candidate's whole sequence (context included), no sharing, CDNA as one
grouped convolution and DNA as an unfold, as the public port of the 2016 code
does them. The layers are the model's own plan (``network.add_layers``), so
the parameter names match and it loads the model's weights. ``vidpred bench
--baseline`` times it beside the model, in the model's memory layout (channels
last for fp32 on a CPU, as PyTorch's performance guide advises for
convolutions: one line any user would write).
"""

from __future__ import annotations

import torch
from torch import nn

from vidpred_ros.errors import InputError
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import add_layers


class PlainLSTM(nn.Module):
    """``c' = c * sigmoid(f + 1) + sigmoid(i) * tanh(j)``, ``h' = tanh(c') * sigmoid(o)``, one 5x5 convolution
    over concat(x, h)."""

    def __init__(self, inputs: int, channels: int):
        super().__init__()
        self.gates = nn.Conv2d(inputs + channels, 4 * channels, 5, padding=2)

    def forward(self, x, state):
        channels = self.gates.out_channels // 4
        h, c = state if state is not None else (x.new_zeros(x.shape[0], channels, *x.shape[2:]),) * 2
        i, j, f, o = torch.split(self.gates(torch.cat([x, h], 1)), channels, 1)
        c = c * torch.sigmoid(f + 1.0) + torch.sigmoid(i) * torch.tanh(j)
        h = torch.tanh(c) * torch.sigmoid(o)
        return h, (h, c)


class PlainPredictor(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        if not config.is_advection or config.drop_last_transform or config.stochastic:
            raise InputError(f"the plain network covers cdna, dna and stp (not {config.name})")
        self.config = config
        add_layers(self, config, PlainLSTM)
        for name in ("state_mean", "state_std", "action_mean", "action_std"):
            self.register_buffer(name, torch.tensor(getattr(config, name)), persistent=False)

    @staticmethod
    def _kernels(logits, dim):
        positive = torch.relu(logits - 1e-12) + 1e-12
        return positive / positive.sum(dim=dim, keepdim=True)

    def step(self, image, state, action, lstm):
        c = self.config
        x = torch.relu(self.enc0_norm(self.enc0(image)))
        h1, lstm[0] = self.lstm1(x, lstm[0])
        h2, lstm[1] = self.lstm2(self.norm1(h1), lstm[1])
        e1 = torch.relu(self.enc1(self.norm2(h2)))
        h3, lstm[2] = self.lstm3(e1, lstm[2])
        h4, lstm[3] = self.lstm4(self.norm3(h3), lstm[3])
        e2 = torch.relu(self.enc2(self.norm4(h4)))
        robot = torch.cat([action, state], 1)
        if c.use_state:
            e2 = torch.cat([e2, robot[:, :, None, None].repeat(1, 1, *e2.shape[2:])], 1)
        h5, lstm[4] = self.lstm5(torch.relu(self.enc3(e2)), lstm[4])
        h5 = self.norm5(h5)
        h6, lstm[5] = self.lstm6(torch.relu(self.enc4(h5)), lstm[5])
        h6 = self.norm6(h6)
        h6 = torch.cat([h6, e1], 1) if c.skips else h6
        h7, lstm[6] = self.lstm7(torch.relu(self.enc5(h6)), lstm[6])
        h7 = self.norm7(h7)
        h7 = torch.cat([h7, x], 1) if c.skips else h7
        e6 = self.enc6_norm(self.enc6(h7))
        e7 = self.enc7(e6) if self.enc7 is not None else None
        gen = 3 if c.generate_pixels else 0
        n, _, height, width = image.shape
        if c.kind == "dna":  # the paper's eq. 1: weight (k, l) takes I(x - k, y - l)
            kernel = self._kernels(e7[:, gen:], 1)
            patches = nn.functional.unfold(image, 5, padding=2).view(n, 3, 25, height, width)
            warped = [(patches * kernel.flip(1)[:, None]).sum(2)]
        elif c.kind == "cdna":  # each sample's K kernels as a grouped convolution, colours as the batch
            kernels = self._kernels(self.cdna_kernels(h5.flatten(1)).view(n, -1, 5, 5), (2, 3))
            count = kernels.shape[1]
            out = nn.functional.conv2d(image.transpose(0, 1), kernels.flip(-1, -2).reshape(n * count, 1, 5, 5),
                                       padding=2, groups=n)
            warped = list(out.view(3, n, count, height, width).permute(1, 2, 0, 3, 4).unbind(1))
        else:
            theta = self.stp_affine(torch.relu(self.stp_hidden(h5.flatten(1)))).view(-1, 2, 3)
            count = theta.shape[0] // n
            grid = nn.functional.affine_grid(theta, [n * count, 3, height, width], align_corners=True)
            out = nn.functional.grid_sample(image.repeat_interleave(count, 0), grid, padding_mode="border",
                                            align_corners=True)
            warped = list(out.view(n, count, 3, height, width).unbind(1))
        images = [image] + ([torch.sigmoid(e7[:, :gen])] if gen else []) + warped
        masks = torch.softmax(self.mask_logits(e6), 1)
        prediction = sum(m[:, None] * im for m, im in zip(masks.unbind(1), images, strict=True))
        return prediction, self.state_pred(robot)

    def forward(self, frames, states, actions):
        """frames (N, K, C, H, W) of context, states (N, S) at the first frame, actions (N, K-1+T, A):
        the T predicted frames (N, T, C, H, W)."""
        context = frames.shape[1]
        lstm = [None] * 7
        state = (states - self.state_mean) / self.state_std
        actions = (actions - self.action_mean) / self.action_std
        image, out = frames[:, 0], []
        for t in range(actions.shape[1]):
            image = frames[:, t] if t < context else image
            image, state = self.step(image, state, actions[:, t], lstm)
            if t >= context - 1:
                out.append(image)
        return torch.stack(out, 1)
