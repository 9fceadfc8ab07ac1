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


def test_nyquist_share_measures_checkerboards() -> None:
    from vidpred_ros.train.metrics import nyquist_share

    y, x = torch.meshgrid(torch.arange(16), torch.arange(16), indexing="ij")
    checkerboard = ((x + y) % 2).float()
    stripes = (x % 2).float()
    smooth = torch.sin(x / 16 * 2 * torch.pi) + torch.cos(y / 16 * 2 * torch.pi)
    shares = nyquist_share(torch.stack([checkerboard, stripes, smooth]))
    torch.testing.assert_close(shares, torch.tensor([1.0, 1.0, 0.0]), atol=1e-6, rtol=0)
    assert nyquist_share(torch.ones(8, 8)) == 0  # no non-DC energy at all


def test_untrained_masks_are_free_of_parity_artefacts_only_with_resize_convolutions() -> None:
    """The 2016 decoder's stride-2 transposed convolutions print a checkerboard into the masks from the start."""
    from vidpred_ros.model import ModelConfig, build_model
    from vidpred_ros.train.metrics import nyquist_share

    torch.manual_seed(0)
    frames = torch.rand(2, 5, 3, 64, 64) * 0.2 + 0.4
    shares = {}
    for name in ("cdna", "cdna-deconv"):
        model = build_model(ModelConfig.for_name(name, "small")).eval()
        with torch.no_grad():
            masks = model(frames, torch.zeros(2, 5, 5), torch.zeros(2, 4, 5), return_masks=True).masks
        shares[name] = float(nyquist_share(masks).mean())
    assert shares["cdna"] < 0.01 < 0.1 < shares["cdna-deconv"]
