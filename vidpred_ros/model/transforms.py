"""The paper's pixel transformations (section 3.1) and mask compositing (3.2).

Kernel convention: the paper's equations are true convolutions,
``J(x, y) = sum_{k,l} m(k, l) I(x - k, y - l)``, so the weight at offset
``(k, l)`` moves content by ``(+k, +l)`` (rows, columns). The 2016 code used
cross-correlation instead; for learned kernels the two are the same up to a
fixed flip, and the paper's form makes returned kernels readable as motion.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import torch
import torch.nn.functional as F

#: The original's normalisation floor: ``relu(k - eps) + eps`` then divide by the sum.
KERNEL_EPS = 1e-12


def normalize_kernels(logits: torch.Tensor, dim: int | tuple[int, ...]) -> torch.Tensor:
    """The original code's kernel normalisation (not a softmax, whatever the paper says)."""
    positive = F.relu(logits - KERNEL_EPS) + KERNEL_EPS
    return positive / positive.sum(dim=dim, keepdim=True)


def shifted_copies(image: torch.Tensor, size: int) -> torch.Tensor:
    """(B, C, H, W) -> (B, size*size, C, H, W): the zero-padded image shifted by every offset of a
    size x size window, row-major; copy (i, j) holds I(y + i - r, x + j - r) with r = size // 2."""
    height, width = image.shape[-2:]
    r = size // 2
    padded = F.pad(image, (r, r, r, r))
    return torch.stack([padded[..., i:i + height, j:j + width] for i in range(size) for j in range(size)], dim=1)


def cdna_transform(image: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """Convolve each sample's image with its own K kernels, same kernel on every colour.

    image: (B, C, H, W); kernels: (B, K, k, k) normalised. Returns (B, K, C, H, W).
    Zero padding, as in the original; no per-sample loop. Two equal formulations:
    without gradients (planning) one grouped convolution, samples as groups, is
    fastest; with gradients a batched matrix product over the shifted copies of
    the image is, because a grouped convolution's backward pass is ~10x slower on
    CPU (and the shifted copies, laid out offset-major, need no transposing copy,
    unlike ``F.unfold``: 2.3x faster forward and backward).
    """
    batch, channels, height, width = image.shape
    num, size = kernels.shape[1], kernels.shape[-1]
    # Flipping turns PyTorch's cross-correlation (and the shifted copies' I(x + k)) into the paper's convolution.
    flipped = kernels.flip(-1, -2).to(image.dtype)
    if not torch.is_grad_enabled():
        stacked = image.transpose(0, 1)  # (C, B, H, W): colours become the conv batch
        out = F.conv2d(stacked, flipped.reshape(batch * num, 1, size, size), padding=size // 2, groups=batch)
        return out.reshape(channels, batch, num, height, width).permute(1, 2, 0, 3, 4)
    copies = shifted_copies(image, size).reshape(batch, size * size, channels * height * width)
    out = torch.bmm(flipped.reshape(batch, num, size * size), copies)
    return out.view(batch, num, channels, height, width)


def dna_transform(image: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """Apply a different normalised k x k kernel at every pixel (paper eq. 1).

    image: (B, C, H, W); kernels: (B, k*k, H, W) normalised over dim 1, the
    k*k axis laid out row-major over offsets (-r..r, -r..r). Zero padding.
    Returns (B, C, H, W).
    """
    size = int(round(kernels.shape[1] ** 0.5))
    copies = shifted_copies(image, size)  # (B, k*k, C, H, W): I(x + i - r, y + j - r)
    # The copies hold I(x + k); the paper weights I(x - k): reverse the offsets.
    weights = kernels.flip(1).unsqueeze(2).to(copies.dtype)
    return (copies * weights).sum(dim=1)


def stp_transform(image: torch.Tensor, affines: torch.Tensor) -> torch.Tensor:
    """Warp the image with K affine maps from output to source coordinates (paper eq. 2).

    image: (B, C, H, W); affines: (B, K, 2, 3) in normalised [-1, 1] coordinates
    with corners aligned (pixel centres at the ends). Bilinear sampling with
    border clamping. Returns (B, K, C, H, W).
    """
    batch, channels, height, width = image.shape
    num = affines.shape[1]
    theta = affines.reshape(batch * num, 2, 3).to(image.dtype)
    grid = F.affine_grid(theta, [batch * num, channels, height, width], align_corners=True)
    repeated = image.unsqueeze(1).expand(batch, num, channels, height, width)
    warped = F.grid_sample(repeated.reshape(batch * num, channels, height, width), grid,
                           mode="bilinear", padding_mode="border", align_corners=True)
    return warped.view(batch, num, channels, height, width)


def composite(parts: Sequence[torch.Tensor], masks: torch.Tensor) -> torch.Tensor:
    """Per-pixel convex combination of the components in ``parts`` ((B, M_i, C, H, W) each, in mask
    order, M_1 + M_2 + ... = M) weighted by masks (B, M, H, W); returns (B, C, H, W).

    Accumulated one component at a time, in the parts' widest dtype: neither the concatenated
    components nor their (B, M, C, H, W) product with the masks is built, which took a quarter of a
    planning rollout's time (the parts are often views, e.g. the CDNA's colour-major output)."""
    count = sum(part.shape[1] for part in parts)
    if count != masks.shape[1]:
        raise ValueError(f"composite: {count} components for {masks.shape[1]} masks")
    dtype = functools.reduce(torch.promote_types, (part.dtype for part in parts))
    weights = masks.to(dtype).unsqueeze(2)
    out = None
    index = 0
    for part in parts:
        for j in range(part.shape[1]):
            weight = weights[:, index]
            out = part[:, j] * weight if out is None else out.addcmul_(part[:, j], weight)
            index += 1
    return out
