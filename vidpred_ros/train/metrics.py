"""Per-frame image metrics by the protocol of docs/metrics.md.

On [0, 1] floats, per image, then averaged over sequences per time step.
PSNR = 10 log10(1 / MSE) over (C, H, W). SSIM: 11x11 Gaussian window with
sigma 1.5, K1 = 0.01, K2 = 0.03, population statistics, computed per channel
on the valid region only (the border a window cannot cover is cropped, not
padded), then averaged. Written here, in torch, so it batches on any device;
a test holds it against scikit-image's reference implementation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F

QUOTED_STEP = 10  # the paper's figures quote the 10th predicted step


def psnr(predicted: torch.Tensor, target: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    """(..., C, H, W) -> (...) PSNR in dB of each image."""
    mse = (predicted.float() - target.float()).square().mean(dim=(-3, -2, -1))
    return 10.0 * torch.log10(1.0 / mse.clamp_min(eps))


def motion_energy(last: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
    """(N, 1, C, H, W) last context frame, (N, T, C, H, W) frames -> (N, T) mean |frame - last|: how much
    a prediction (or the true future) changes the scene."""
    return (frames.float() - last.float()).abs().mean(dim=(-3, -2, -1))


def relative_motion(per_step: Mapping[str, Sequence[float]], step: int = QUOTED_STEP) -> dict[str, float]:
    """Each action set's motion energy at ``step`` (the last step if the horizon is shorter) over the
    recorded actions'."""
    at = min(step, len(per_step["recorded"])) - 1
    return {kind: energy[at] / per_step["recorded"][at] for kind, energy in per_step.items()}


def _gaussian_window(size: int, sigma: float, device: torch.device) -> torch.Tensor:
    coords = torch.arange(size, dtype=torch.float32, device=device) - (size - 1) / 2
    g = torch.exp(-coords.square() / (2 * sigma ** 2))
    g = g / g.sum()
    return (g[:, None] * g[None, :])[None, None]


def ssim(predicted: torch.Tensor, target: torch.Tensor, window: int = 11, sigma: float = 1.5,
         k1: float = 0.01, k2: float = 0.03) -> torch.Tensor:
    """(..., C, H, W) -> (...) mean SSIM of each image over channels and valid pixels."""
    shape = predicted.shape
    x = predicted.float().reshape(-1, 1, *shape[-2:])
    y = target.float().reshape(-1, 1, *shape[-2:])
    kernel = _gaussian_window(window, sigma, x.device)
    mu_x, mu_y = F.conv2d(x, kernel), F.conv2d(y, kernel)
    sxx = F.conv2d(x * x, kernel) - mu_x ** 2
    syy = F.conv2d(y * y, kernel) - mu_y ** 2
    sxy = F.conv2d(x * y, kernel) - mu_x * mu_y
    c1, c2 = k1 ** 2, k2 ** 2
    value = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x ** 2 + mu_y ** 2 + c1) * (sxx + syy + c2))
    per_channel = value.mean(dim=(-3, -2, -1)).reshape(*shape[:-2])
    return per_channel.mean(dim=-1)


def nyquist_share(images: torch.Tensor) -> torch.Tensor:
    """(..., H, W) -> (...) the share of each image's non-DC spectral energy at the Nyquist row or column.

    A checkerboard (values alternating by pixel parity) puts all its energy there; natural images
    and smooth masks very little (ground-truth frames of our data: under 0.1 %).
    """
    spectrum = torch.fft.fft2(images.float()).abs().square()
    height, width = images.shape[-2:]
    total = spectrum.sum(dim=(-2, -1)) - spectrum[..., 0, 0]
    nyquist = spectrum[..., height // 2, :].sum(-1) + spectrum[..., :, width // 2].sum(-1) \
        - spectrum[..., height // 2, width // 2]
    return nyquist / total.clamp_min(1e-20)


def best_mean_worst(values: torch.Tensor) -> dict[str, torch.Tensor]:
    """(N, S, T) a metric of S samples per sequence and step -> {"best", "mean", "worst"}: (N, T).

    Best and worst are, per sequence, the samples with the highest and lowest mean over the steps, each
    reported at every step (the protocol of Lee et al. 2018, SAVP, and Babaeizadeh et al. 2018); mean
    averages the samples at each step.
    """
    overall = values.mean(dim=2)

    def pick(index: torch.Tensor) -> torch.Tensor:
        return values.gather(1, index[:, None, None].expand(-1, 1, values.shape[2]))[:, 0]

    return {"best": pick(overall.argmax(dim=1)), "mean": values.mean(dim=1), "worst": pick(overall.argmin(dim=1))}


def truth_rank(samples: torch.Tensor, truth: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """(N, S) a statistic of S samples, (N,) the truth's -> (N,) the truth's rank among the samples, 0..S,
    ties split at random. Samples drawn from the true distribution give every rank with probability
    1 / (S + 1) (a rank histogram, as ensemble forecasts are checked)."""
    below = (samples < truth[:, None]).sum(dim=1)
    ties = (samples == truth[:, None]).sum(dim=1)
    return below + (torch.rand(below.shape, generator=generator) * (ties + 1)).floor().long().clamp(max=ties)


def spearman(x: torch.Tensor, y: torch.Tensor) -> float:
    """Spearman's rank correlation of two (N,) samples (no ties expected: continuous values)."""
    ranks = [v.argsort().argsort().double() for v in (x, y)]
    centred = [r - r.mean() for r in ranks]
    return float((centred[0] * centred[1]).sum() / (centred[0].norm() * centred[1].norm()).clamp_min(1e-12))
