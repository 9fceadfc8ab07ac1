"""Designated-pixel and goal-image costs against hand-made transforms whose answer is known."""

import numpy as np
import pytest
import torch

from vidpred_ros.errors import InputError
from vidpred_ros.model import ModelConfig, VideoPredictor, build_model
from vidpred_ros.serve.costs import FINAL_WEIGHT, Goal, expected_distances, expected_positions, pixel_maps_at, score

SIZE = 16
TINY = (4, 4, 8, 8, 8, 8, 4)


def rigged(name: str, mask_logits: dict[int, float], shift_u: int = 1) -> VideoPredictor:
    """A model whose first transform moves content by ``shift_u`` columns, whatever it sees,
    and whose masks are the softmax of fixed logits per component (others -50)."""
    model = build_model(ModelConfig.for_name(name, "small", lstm_sizes=TINY, image_size=SIZE))
    config = model.config
    k, r = config.kernel_size, config.kernel_size // 2
    with torch.no_grad():
        if config.kind == "cdna":
            model.cdna_kernels.weight.zero_()
            bias = torch.zeros(config.num_transforms, k, k)
            bias[:, r, r + shift_u] = 1.0  # paper convention: weight at offset (0, +1) moves content +1 column
            model.cdna_kernels.bias.copy_(bias.flatten())
        elif config.kind == "dna":
            model.enc7.weight.zero_()
            bias = torch.zeros(model.generated_channels + k * k)
            bias[model.generated_channels + r * k + r + shift_u] = 1.0  # offsets row-major
            model.enc7.bias.copy_(bias)
        else:  # stp: output pixel x samples the source at x - shift, corners aligned
            step = 2.0 / (SIZE - 1)
            model.stp_affine.bias.copy_(torch.tensor([1.0, 0.0, -shift_u * step, 0.0, 1.0, 0.0]).repeat(
                config.num_transforms))
        model.mask_logits.weight.zero_()
        logits = torch.full((model.num_masks,), -50.0)
        for index, value in mask_logits.items():
            logits[index] = value
        model.mask_logits.bias.copy_(logits)
    return model.eval()


def imagine(model: VideoPredictor, designated: np.ndarray, horizon: int = 3, candidates: int = 2):
    frames = torch.rand(2, 3, SIZE, SIZE)
    return model.rollout(frames, torch.randn(2, 5), torch.randn(1, 5), torch.randn(candidates, horizon, 5),
                         pixel_maps=pixel_maps_at(designated, SIZE))


# Mask index of the first transformed image: after the previous frame and the generated image (if any).
FIRST_TRANSFORMED = {"cdna": 2, "dna": 1, "stp": 2, "dna-gen": 2, "cdna-faithful": 2}


@pytest.mark.parametrize("name", list(FIRST_TRANSFORMED))
def test_a_shift_transform_moves_the_designated_pixel_one_pixel_per_step(name: str) -> None:
    model = rigged(name, {FIRST_TRANSFORMED[name]: 50.0})
    out = imagine(model, np.array([[5.0, 7.0], [9.0, 3.0]]))
    positions = expected_positions(out.pixel_maps)
    expected = torch.tensor([[[6.0, 7.0], [10.0, 3.0]], [[7.0, 7.0], [11.0, 3.0]], [[8.0, 7.0], [12.0, 3.0]]])
    torch.testing.assert_close(positions, expected.expand(2, 3, 2, 2), atol=1e-4, rtol=0)
    # Interior pixels lose no mass under a shift
    torch.testing.assert_close(out.pixel_maps.sum(dim=(-2, -1)), torch.ones(2, 3, 2), atol=1e-4, rtol=0)


def test_the_generated_image_carries_no_mass() -> None:
    # Half the mask on the previous frame, half on the generated image: mass halves each step, stays put.
    model = rigged("cdna", {0: 0.0, 1: 0.0})
    out = imagine(model, np.array([[5.0, 7.0]]))
    mass = out.pixel_maps.sum(dim=(-2, -1))[0, :, 0]
    torch.testing.assert_close(mass, torch.tensor([0.5, 0.25, 0.125]), atol=1e-4, rtol=0)
    torch.testing.assert_close(expected_positions(out.pixel_maps)[0, :, 0], torch.tensor([[5.0, 7.0]] * 3),
                               atol=1e-4, rtol=0)


def test_pixel_maps_follow_the_mask_mixture() -> None:
    # Equal masks on the previous frame and a +1 shift: the map spreads binomially, mean +0.5 per step.
    model = rigged("stp", {0: 0.0, 2: 0.0})
    out = imagine(model, np.array([[4.0, 4.0]]), horizon=2, candidates=1)
    row = out.pixel_maps[0, 1, 0, 4, 4:7]
    torch.testing.assert_close(row, torch.tensor([0.25, 0.5, 0.25]), atol=1e-4, rtol=0)
    torch.testing.assert_close(expected_positions(out.pixel_maps)[0, :, 0, 0], torch.tensor([4.5, 5.0]),
                               atol=1e-4, rtol=0)


def test_designated_pixel_cost_is_weighted_expected_distance_to_goal() -> None:
    model = rigged("cdna", {2: 50.0})
    designated = np.array([[5.0, 7.0]])
    out = imagine(model, designated)
    result = score(out, Goal(designated_pixels=designated, goal_pixels=np.array([[8.0, 7.0]])))
    torch.testing.assert_close(result.step_costs, torch.tensor([[2.0, 1.0, 0.0]] * 2), atol=1e-3, rtol=0)
    torch.testing.assert_close(result.costs, torch.tensor([3.0, 3.0]), atol=1e-3, rtol=0)  # 2 + 1 + 10 x 0
    weighted = score(out, Goal(designated_pixels=designated, goal_pixels=np.array([[8.0, 7.0]]),
                               step_weights=np.array([0.0, 1.0, 0.0], np.float32)))
    torch.testing.assert_close(weighted.costs, torch.tensor([1.0, 1.0]), atol=1e-3, rtol=0)
    assert result.pixel_positions.shape == (2, 3, 1, 2)


def test_expected_distance_of_a_split_map() -> None:
    maps = torch.zeros(1, SIZE, SIZE)
    maps[0, 0, 0], maps[0, 4, 3] = 1.0, 3.0  # renormalised: 1/4 at (0, 0), 3/4 at (u=3, v=4), 5 px away
    assert expected_distances(maps, np.array([[0.0, 0.0]])).item() == pytest.approx(3.75)
    torch.testing.assert_close(expected_positions(maps)[0], torch.tensor([2.25, 3.0]))


def test_bilinear_maps_have_unit_mass_and_the_right_mean() -> None:
    maps = pixel_maps_at(np.array([[2.25, 3.5], [15.0, 0.0]]), SIZE)
    torch.testing.assert_close(maps.sum(dim=(1, 2)), torch.ones(2))
    torch.testing.assert_close(expected_positions(maps), torch.tensor([[2.25, 3.5], [15.0, 0.0]]))
    assert maps[1, 0, 15] == 1.0  # one-hot at an integer pixel, also on the border


def test_goal_image_cost_is_the_mse_of_the_last_frame_by_default() -> None:
    rng = np.random.default_rng(0)
    goal_image = rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    goal_float = torch.from_numpy(goal_image).permute(2, 0, 1).float() / 255
    frames = torch.rand(3, 4, 3, SIZE, SIZE)
    frames[1, -1] = goal_float
    result = score(type("P", (), {"frames": frames, "pixel_maps": None})(), Goal(goal_image=goal_image))
    reference = ((frames[:, -1] - goal_float) ** 2).mean(dim=(1, 2, 3))
    torch.testing.assert_close(result.costs, reference)
    assert result.costs[1] == pytest.approx(0.0, abs=1e-10) and result.pixel_positions is None
    every = Goal(goal_image=goal_image, step_weights=np.ones(4, np.float32)).weights(4)
    np.testing.assert_array_equal(every, np.ones(4))


def test_default_weights_follow_the_reference() -> None:
    pixels = Goal(designated_pixels=np.zeros((1, 2)), goal_pixels=np.zeros((1, 2)))
    np.testing.assert_array_equal(pixels.weights(4), [1, 1, 1, FINAL_WEIGHT])


@pytest.mark.parametrize("goal,message", [
    (Goal(), "either designated_pixels"),
    (Goal(designated_pixels=np.zeros((1, 2)), goal_pixels=np.zeros((1, 2)),
          goal_image=np.zeros((SIZE, SIZE, 3), np.uint8)), "either designated_pixels"),
    (Goal(designated_pixels=np.zeros((1, 2))), "goal_pixels must be"),
    (Goal(designated_pixels=np.zeros((2, 2)), goal_pixels=np.zeros((1, 2))), "must pair up"),
    (Goal(designated_pixels=np.array([[3.0, 16.5]]), goal_pixels=np.zeros((1, 2))), r"designated_pixels\[0\]"),
    (Goal(designated_pixels=np.array([[np.nan, 1.0]]), goal_pixels=np.zeros((1, 2))), "non-finite"),
    (Goal(goal_image=np.zeros((8, 8, 3), np.uint8)), "goal_image must be"),
    (Goal(goal_image=np.zeros((SIZE, SIZE, 3), np.uint8), step_weights=np.ones(2)), "step_weights must be 3"),
])
def test_bad_goals_are_named(goal: Goal, message: str) -> None:
    with pytest.raises(InputError, match=message):
        goal.validate(SIZE, 3)


def test_pixel_maps_need_an_advection_model() -> None:
    model = build_model(ModelConfig.for_name("raw", "small", lstm_sizes=TINY, image_size=SIZE))
    with pytest.raises(InputError, match="raw regresses pixels"):
        imagine(model, np.array([[1.0, 1.0]]))
    with pytest.raises(InputError, match="pixel_maps must have"):
        model.rollout(torch.rand(2, 3, SIZE, SIZE), torch.randn(2, 5), torch.randn(1, 5), torch.randn(1, 2, 5),
                      pixel_maps=torch.zeros(1, 8, 8))


def test_copy_baseline_keeps_the_map_where_it_is() -> None:
    model = build_model(ModelConfig.for_name("copy", "small", image_size=SIZE))
    out = imagine(model, np.array([[3.0, 4.0]]))
    torch.testing.assert_close(expected_positions(out.pixel_maps)[:, :, 0], torch.tensor([[3.0, 4.0]]).expand(2, 3, 2))


@pytest.mark.parametrize("name", ["cdna", "dna", "stp"])
def test_tracking_pixel_maps_leaves_the_frames_unchanged(name: str) -> None:
    # The maps ride along as extra channels of the frame's transforms; the frames must not notice.
    torch.manual_seed(4)
    model = build_model(ModelConfig.for_name(name, "small", lstm_sizes=TINY, image_size=SIZE)).eval()
    context = (torch.rand(2, 3, SIZE, SIZE), torch.randn(2, 5), torch.randn(1, 5), torch.randn(3, 4, 5))
    tracked = model.rollout(*context, pixel_maps=pixel_maps_at(np.array([[5.0, 7.0]]), SIZE))
    plain = model.rollout(*context)
    torch.testing.assert_close(tracked.frames, plain.frames, rtol=0, atol=1e-6)
    assert plain.pixel_maps is None and tracked.pixel_maps.shape == (3, 4, 1, SIZE, SIZE)
