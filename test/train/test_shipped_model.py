"""The shipped model on the shipped novel-object pushes: the claims a user of the default model relies on."""

import pytest
import torch

from vidpred_ros import assets
from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import convert_all
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.train.evaluate import ONE_WINDOW_PER_EPISODE, model_metrics


@pytest.fixture(scope="module")
def shipped(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    model = load_model(assets.DEFAULT_MODEL).eval()
    out = tmp_path_factory.mktemp("novel") / "shards"
    convert_all([assets.sample_bag("novel")], out, ConversionOptions(image_size=model.config.image_size),
                progress=False)
    # The evaluation's windows: each push from its first frame (docs/metrics.md).
    data = ShardDataset(out, sequence_length=model.config.context_frames + 10, split="all",
                        stride=ONE_WINDOW_PER_EPISODE)
    with torch.no_grad():
        return model, model_metrics(model, data, context=model.config.context_frames, batch_size=8,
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
    its answer levels off from step 6 on, and its lead at the last step alone is within 2 % either way."""
    _, result = shipped
    zero, recorded, faster = (result.motion_energy[k] for k in ("zero", "recorded", "scale:1.5"))
    assert zero[-1] < 0.3 * recorded[-1]
    assert sum(faster) > 1.1 * sum(recorded)
    assert result.action_psnr["recorded"][-1] > max(result.action_psnr["zero"][-1], result.action_psnr["scale:1.5"][-1])
