"""The metrics against reference implementations (numpy PSNR, scikit-image SSIM with the protocol's settings)."""

import numpy as np
import pytest
import torch

from vidpred_ros.train.metrics import best_mean_worst, psnr, spearman, ssim, truth_rank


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


def test_best_mean_and_worst_pick_whole_samples() -> None:
    # Two sequences, three samples, two steps: best/worst are the samples with the best/worst mean.
    values = torch.tensor([[[30.0, 10.0], [25.0, 24.0], [20.0, 21.0]],
                           [[5.0, 5.0], [9.0, 1.0], [6.0, 6.0]]])
    picked = best_mean_worst(values)
    torch.testing.assert_close(picked["best"], torch.tensor([[25.0, 24.0], [6.0, 6.0]]))
    torch.testing.assert_close(picked["worst"], torch.tensor([[30.0, 10.0], [5.0, 5.0]]))
    torch.testing.assert_close(picked["mean"], values.mean(dim=1))


def test_the_truths_rank_is_uniform_when_it_is_one_more_sample() -> None:
    g = torch.Generator().manual_seed(0)
    samples = torch.tensor([[1.0, 2.0, 3.0]] * 4)
    ranks = truth_rank(samples, torch.tensor([0.0, 1.5, 9.0, 2.5]), g)
    assert ranks.tolist() == [0, 1, 3, 2]
    tied = truth_rank(torch.ones(2000, 3), torch.ones(2000), g)  # all tied: spread evenly over 0..3
    assert set(tied.tolist()) == {0, 1, 2, 3} and (tied.bincount() - 500).abs().max() < 80
    draws = torch.randn(4000, 10, generator=g)
    counts = truth_rank(draws[:, 1:], draws[:, 0], g).bincount(minlength=10).double()
    chi2 = ((counts - 400) ** 2 / 400).sum()
    assert chi2 < 27.9  # the chi-square test at p = 0.001 with 9 degrees of freedom: flat
    assert truth_rank(draws[:, 1:], draws[:, 0] * 3, g).bincount(minlength=10)[[0, 9]].sum() > 2000  # too narrow


def test_spearman_is_the_rank_correlation() -> None:
    x = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert spearman(x, x.exp()) == pytest.approx(1.0)
    assert spearman(x, -x) == pytest.approx(-1.0)
