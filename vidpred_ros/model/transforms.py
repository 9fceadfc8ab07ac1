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


def dna_transform(image: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """Apply a different normalised k x k kernel at every pixel (paper eq. 1).

    image: (B, C, H, W); kernels: (B, k*k, H, W) normalised over dim 1, the
    k*k axis laid out row-major over offsets (-r..r, -r..r). Zero padding.
    Returns (B, C, H, W), in the image's dtype. Accumulated one offset at a time
    over views of the padded image: the k*k shifted copies are never built.
    The offsets' weights are taken apart by one ``unbind``, whose gradient is one
    stack: indexing them one by one made each offset's gradient a zero-filled
    (B, k*k, H, W) tensor added into the next, a sixth of a training step.
    """
    size = int(round(kernels.shape[1] ** 0.5))
    r = size // 2
    height, width = image.shape[-2:]
    padded = F.pad(image, (r, r, r, r))
    weights = kernels.to(image.dtype).unsqueeze(2).unbind(1)
    out = None
    for index in range(size * size):
        i, j = divmod(index, size)
        # The view holds I(x + i - r, y + j - r); the paper weights I(x - k): the offsets reversed.
        view, weight = padded[..., i:i + height, j:j + width], weights[size * size - 1 - index]
        out = view * weight if out is None else out.addcmul_(view, weight)
    return out


def cdna_composite(image: torch.Tensor, kernels: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """The CDNA's transformed images composited: sum_k masks_k * (kernel_k convolved with the image).

    image: (B, C, H, W); kernels: (B, K, k, k) normalised, the same kernel on every
    colour; masks: (B, K, H, W). Returns (B, C, H, W). By linearity this is one
    per-pixel kernel, sum_k masks_k(x) kernel_k, applied like DNA's: the K
    transformed images are never built: on a CPU 5x faster than a grouped
    convolution (samples as groups) followed by compositing, and a training
    step of the small CDNA 10 % faster (docs/benchmarks.md).
    """
    batch, num, size = kernels.shape[:3]
    height, width = masks.shape[-2:]
    # Built in the image's dtype even under autocast: converting a bf16 product back cost more than the product.
    with torch.autocast(image.device.type, enabled=False):
        per_pixel = torch.bmm(kernels.reshape(batch, num, size * size).transpose(1, 2).to(image.dtype),
                              masks.reshape(batch, num, height * width).to(image.dtype))
    return dna_transform(image, per_pixel.view(batch, size * size, height, width))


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
    planning rollout's time (the parts are often views, e.g. the CDNA's colour-major output). The
    masks and components are taken apart by ``unbind``, as in ``dna_transform``."""
    count = sum(part.shape[1] for part in parts)
    if count != masks.shape[1]:
        raise ValueError(f"composite: {count} components for {masks.shape[1]} masks")
    dtype = functools.reduce(torch.promote_types, (part.dtype for part in parts))
    weights = masks.to(dtype).unsqueeze(2).unbind(1)
    components = [component for part in parts for component in part.unbind(1)]
    out = None
    for component, weight in zip(components, weights, strict=True):
        out = component * weight if out is None else out.addcmul_(component, weight)
    return out
