"""The pixel transforms against direct loop implementations of the paper's equations."""

import numpy as np
import pytest
import torch

from vidpred_ros.model.transforms import cdna_composite, composite, dna_transform, normalize_kernels, stp_transform


def loop_convolution(image: np.ndarray, kernel: np.ndarray, y: int, x: int) -> np.ndarray:
    """J(x, y) = sum_{k,l} m(k, l) I(x - k, y - l) with zero padding, offsets -r..r."""
    channels, height, width = image.shape
    r = kernel.shape[0] // 2
    value = np.zeros(channels)
    for k in range(-r, r + 1):
        for j in range(-r, r + 1):
            yy, xx = y - k, x - j
            if 0 <= yy < height and 0 <= xx < width:
                value += kernel[k + r, j + r] * image[:, yy, xx]
    return value


def test_normalize_kernels_is_relu_shift_then_sum() -> None:
    logits = torch.tensor([[-1.0, 0.0, 2.0, 6.0]])
    kernel = normalize_kernels(logits, dim=1)
    positive = torch.clamp(logits - 1e-12, min=0) + 1e-12
    torch.testing.assert_close(kernel, positive / positive.sum())
    assert torch.all(kernel > 0)


def one_hot_masks(batch: int, num: int, height: int, width: int, chosen: int) -> torch.Tensor:
    masks = torch.zeros(batch, num, height, width, dtype=torch.float64)
    masks[:, chosen] = 1.0
    return masks


@pytest.mark.parametrize("grad", [True, False], ids=["training", "planning"])
def test_cdna_composite_matches_loop_convolution_then_masks(grad: bool) -> None:
    rng = np.random.default_rng(1)
    image = rng.random((2, 3, 7, 9))
    kernels = rng.random((2, 4, 5, 5))
    kernels /= kernels.sum(axis=(2, 3), keepdims=True)
    masks = rng.random((2, 4, 7, 9))
    masks /= masks.sum(axis=1, keepdims=True)
    tensors = [torch.from_numpy(a).requires_grad_(grad) for a in (image, kernels, masks)]
    with torch.set_grad_enabled(grad):
        out = cdna_composite(*tensors)
    assert out.shape == (2, 3, 7, 9)
    for b in range(2):
        for y in range(7):
            for x in range(9):
                expected = sum(masks[b, n, y, x] * loop_convolution(image[b], kernels[b, n], y, x) for n in range(4))
                np.testing.assert_allclose(out[b, :, y, x].detach().numpy(), expected, rtol=1e-10, atol=1e-12)
    if grad:  # the gradients of the per-pixel form are those of the paper's: checked numerically
        assert torch.autograd.gradcheck(lambda i, k, m: cdna_composite(i, k, m), tuple(tensors))
        # one mask at a time picks out one transformed image
        for n in range(4):
            picked = cdna_composite(tensors[0], tensors[1], one_hot_masks(2, 4, 7, 9, n)).detach().numpy()
            np.testing.assert_allclose(picked[1, :, 3, 4], loop_convolution(image[1], kernels[1, n], 3, 4),
                                       rtol=1e-10, atol=1e-12)


def test_dna_matches_loop_convolution() -> None:
    rng = np.random.default_rng(2)
    image = rng.random((2, 3, 6, 8))
    kernels = rng.random((2, 25, 6, 8))
    kernels /= kernels.sum(axis=1, keepdims=True)
    out = dna_transform(torch.from_numpy(image), torch.from_numpy(kernels)).numpy()
    for b in range(2):
        for y in range(6):
            for x in range(8):
                kernel = kernels[b, :, y, x].reshape(5, 5)
                np.testing.assert_allclose(out[b, :, y, x], loop_convolution(image[b], kernel, y, x),
                                           rtol=1e-10, atol=1e-12)


def loop_bilinear(image: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """J(x_t, y_t) = sum_{k,l} I(k, l) max(0, 1-|x_s-k|) max(0, 1-|y_s-l|), source clamped to the border."""
    channels, height, width = image.shape
    out = np.zeros_like(image)
    for yt in range(height):
        for xt in range(width):
            xn, yn = -1 + 2 * xt / (width - 1), -1 + 2 * yt / (height - 1)
            xs_n, ys_n = affine @ np.array([xn, yn, 1.0])
            xs = np.clip((xs_n + 1) * (width - 1) / 2, 0, width - 1)
            ys = np.clip((ys_n + 1) * (height - 1) / 2, 0, height - 1)
            for row in range(height):
                for k in range(width):
                    weight = max(0.0, 1 - abs(xs - k)) * max(0.0, 1 - abs(ys - row))
                    if weight:
                        out[:, yt, xt] += weight * image[:, row, k]
    return out


def test_stp_matches_loop_bilinear_with_border_clamping() -> None:
    rng = np.random.default_rng(3)
    image = rng.random((1, 3, 6, 7))
    affines = np.array([[[0.9, 0.2, 0.3], [-0.1, 1.1, -0.4]],   # rotation-ish, shifted
                        [[1.0, 0.0, 0.8], [0.0, 1.0, 0.0]],     # far shift: border clamping
                        [[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]]])[None]  # zoom
    out = stp_transform(torch.from_numpy(image), torch.from_numpy(affines)).numpy()
    for n in range(3):
        np.testing.assert_allclose(out[0, n], loop_bilinear(image[0], affines[0, n]), rtol=1e-9, atol=1e-9)


def test_delta_kernels_and_identity_affine_reproduce_the_input_exactly() -> None:
    image = torch.rand(2, 3, 8, 8)
    delta = torch.zeros(2, 3, 5, 5)
    delta[:, :, 2, 2] = 1.0
    for chosen in range(3):
        assert torch.equal(cdna_composite(image, delta, one_hot_masks(2, 3, 8, 8, chosen).float()), image)
    per_pixel = torch.zeros(2, 25, 8, 8)
    per_pixel[:, 12] = 1.0
    assert torch.equal(dna_transform(image, per_pixel), image)
    identity = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]).expand(2, 4, 2, 3)
    torch.testing.assert_close(stp_transform(image, identity), image[:, None].expand(-1, 4, -1, -1, -1),
                               rtol=0, atol=1e-6)


@pytest.mark.parametrize("dy,dx", [(0, 1), (1, 0), (-2, 1)])
def test_shift_kernel_moves_content_by_its_offset(dy: int, dx: int) -> None:
    image = torch.zeros(1, 3, 9, 9)
    image[0, :, 4, 4] = 1.0
    kernel = torch.zeros(1, 1, 5, 5)
    kernel[0, 0, 2 + dy, 2 + dx] = 1.0
    moved = cdna_composite(image, kernel, torch.ones(1, 1, 9, 9))[0]
    expected = torch.zeros(3, 9, 9)
    expected[:, 4 + dy, 4 + dx] = 1.0
    assert torch.equal(moved, expected)
    per_pixel = kernel.reshape(1, 25, 1, 1).expand(1, 25, 9, 9)
    assert torch.equal(dna_transform(image, per_pixel)[0], expected)


def test_one_pixel_affine_shift() -> None:
    image = torch.zeros(1, 1, 9, 9)
    image[0, 0, 4, 4] = 1.0
    step = 2 / 8  # one pixel in normalised, corner-aligned coordinates
    # Output (x, y) samples source (x - 1, y): content moves one column right.
    affine = torch.tensor([[[[1.0, 0.0, -step], [0.0, 1.0, 0.0]]]])
    moved = stp_transform(image, affine)[0, 0, 0]
    expected = torch.zeros(9, 9)
    expected[4, 5] = 1.0
    torch.testing.assert_close(moved, expected, rtol=0, atol=1e-6)


def test_composite_is_mask_weighted_sum() -> None:
    torch.manual_seed(0)
    components = torch.rand(2, 4, 3, 4, 4, dtype=torch.float64)
    masks = torch.softmax(torch.randn(2, 4, 4, 4, dtype=torch.float64), dim=1)
    expected = (components * masks.unsqueeze(2)).sum(dim=1)
    torch.testing.assert_close(composite([components], masks), expected)
    # Parts in mask order, views and mixed dtypes: computed in the widest.
    colour_major = components.permute(2, 0, 1, 3, 4).contiguous().permute(1, 2, 0, 3, 4)  # a strided view
    parts = [components[:, :1].float(), colour_major[:, 1:]]
    mixed = composite(parts, masks.float())
    assert mixed.dtype == torch.float64 and not parts[1].is_contiguous()
    torch.testing.assert_close(mixed, expected)
    with pytest.raises(ValueError, match="3 components for 4 masks"):
        composite([components[:, :3]], masks)
