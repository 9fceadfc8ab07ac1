"""The metrics against reference implementations (numpy PSNR, scikit-image SSIM with the protocol's settings)."""

import numpy as np
import pytest
import torch

from vidpred_ros.train.metrics import psnr, ssim


def test_psnr_is_per_image() -> None:
    a = torch.rand(2, 3, 3, 16, 16)
    b = (a + 0.1 * torch.randn_like(a)).clamp(0, 1)
    values = psnr(b, a)
    assert values.shape == (2, 3)
    mse = ((b - a) ** 2).numpy().reshape(2, 3, -1).mean(-1)
    np.testing.assert_allclose(values.numpy(), 10 * np.log10(1 / mse), rtol=1e-5)


def test_ssim_matches_scikit_image() -> None:
    metrics = pytest.importorskip("skimage.metrics")
    rng = np.random.default_rng(0)
    a = rng.random((3, 32, 32)).astype(np.float32)
    b = np.clip(a + 0.2 * rng.standard_normal(a.shape), 0, 1).astype(np.float32)
    ours = ssim(torch.from_numpy(b)[None], torch.from_numpy(a)[None]).item()
    reference = metrics.structural_similarity(a, b, data_range=1.0, channel_axis=0, gaussian_weights=True,
                                              sigma=1.5, use_sample_covariance=False, win_size=11)
    assert ours == pytest.approx(reference, abs=1e-4)
    assert ssim(torch.from_numpy(a)[None], torch.from_numpy(a)[None]).item() == pytest.approx(1.0, abs=1e-6)
