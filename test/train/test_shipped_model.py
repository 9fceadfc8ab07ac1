"""The shipped models on the shipped novel-object pushes: the claims a user of each relies on."""

from pathlib import Path

import pytest
import torch

from vidpred_ros import assets
from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import convert_all
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.train.evaluate import ONE_WINDOW_PER_EPISODE, model_metrics, sample_metrics

HORIZON = 10


@pytest.fixture(scope="module")
def novel(tmp_path_factory: pytest.TempPathFactory) -> ShardDataset:
    """The evaluation's windows of the shipped novel-object pushes: each push from its first frame
    (docs/metrics.md), at the shipped models' 64x64 and 2 context frames."""
    out = tmp_path_factory.mktemp("novel") / "shards"
    convert_all([assets.sample_bag("novel")], out, ConversionOptions(image_size=64), progress=False)
    return ShardDataset(out, sequence_length=2 + HORIZON, split="all", stride=ONE_WINDOW_PER_EPISODE)


@pytest.fixture(scope="module", params=[assets.DEFAULT_MODEL, assets.STOCHASTIC_MODEL], ids=lambda p: p.stem)
def shipped(request: pytest.FixtureRequest, novel: ShardDataset) -> tuple:
    model = load_model(Path(request.param)).eval()
    with torch.no_grad():
        return model, model_metrics(model, novel, context=model.config.context_frames, batch_size=8,
                                    device=torch.device("cpu"))[1]


def test_the_shipped_masks_carry_no_checkerboard_and_pick_out_the_static_background(shipped: tuple) -> None:
    """The model shipped before the resize-convolution default failed both: 52 % Nyquist share, 0.46 background."""
    model, result = shipped
    assert model.config.upsample == "resize"
    assert result.mask_nyquist < 0.05
    assert result.background_static > 0.9 > 0.5 > result.background_changing


def test_the_shipped_model_follows_its_actions(shipped: tuple) -> None:
    """Holding the last commanded pose changes the scene little (the paper's contrast: at most 0.3 of the recorded
    pushes' change; the model shipped before it, trained without hover waits, predicted 0.97), pushing further
    more (docs/shipped-model.md has the figures). 1.5x is compared over the whole horizon: on these four pushes
    its answer levels off from step 6 on, and its lead at the last step alone is within 2 % either way. The
    stochastic model answers so under one latent per push, the same under every action set."""
    _, result = shipped
    zero, recorded, faster = (result.motion_energy[k] for k in ("zero", "recorded", "scale:1.5"))
    assert zero[-1] < 0.3 * recorded[-1]
    assert sum(faster) > 1.1 * sum(recorded)
    assert result.action_psnr["recorded"][-1] > max(result.action_psnr["zero"][-1], result.action_psnr["scale:1.5"][-1])


def test_the_shipped_stochastic_model_imagines_futures_around_the_deterministic_one(novel: ShardDataset) -> None:
    """Its draws differ, their best lies above the deterministic model from step 5 on and their mean near it
    (docs/shipped-model.md has the figures on 60 held-out pushes)."""
    cpu = torch.device("cpu")
    stochastic, deterministic = (load_model(p).eval() for p in (assets.STOCHASTIC_MODEL, assets.DEFAULT_MODEL))
    assert stochastic.config.stochastic and not deterministic.config.stochastic
    draws = sample_metrics(stochastic, novel, context=2, samples=20, device=cpu)
    single = sample_metrics(deterministic, novel, context=2, samples=1, device=cpu)
    assert min(draws.spread[4:]) > 0.003
    assert all(b > d for b, d in zip(draws.psnr["best"][4:], single.psnr["mean"][4:], strict=True))
    assert all(m > d - 0.5 for m, d in zip(draws.psnr["mean"], single.psnr["mean"], strict=True))
