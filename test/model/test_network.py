"""The trunk, heads, unrolling and bad-input handling of the models."""

import math

import pytest
import torch

from vidpred_ros.errors import InputError
from vidpred_ros.model import ModelConfig, VideoPredictor, build_model, scheduled_sampling_count
from vidpred_ros.model.flops import macs_per_frame, model_info

# A narrow trunk keeps these tests fast; the architecture is the same.
TINY = (4, 4, 8, 8, 8, 8, 4)


def tiny(name: str, **overrides) -> VideoPredictor:
    options = {"lstm_sizes": TINY, "image_size": 16, **overrides}
    return build_model(ModelConfig.for_name(name, "small", **options))


def sequence(batch: int = 3, length: int = 5, size: int = 16):
    return torch.rand(batch, length, 3, size, size), torch.randn(batch, length, 5), torch.randn(batch, length - 1, 5)


@pytest.mark.parametrize("name,expected", [("cdna", 8.31e6), ("dna", 6.26e6), ("stp", 7.09e6)])
def test_paper_parameter_counts_match_reference(name: str, expected: float) -> None:
    count = sum(p.numel() for p in build_model(ModelConfig.for_name(name, "paper")).parameters())
    assert abs(count - expected) / expected < 0.02


def test_paper_preset_cost_and_small_preset_at_most_a_sixteenth() -> None:
    original = model_info(build_model(ModelConfig.for_name("cdna-deconv", "paper")))  # the 2016 layers
    assert original["macs_per_frame"] == pytest.approx(1.75e9, rel=0.02)
    assert original["macs_by_layer"]["lstm7.gates"] == pytest.approx(0.42e9, rel=0.01)
    assert original["convlstm_share"] > 0.94
    # Resize-convolutions, computed as 4x4 stride-2 transposed convolutions: 16/9 of the 2016 layers' cost.
    paper = model_info(build_model(ModelConfig.for_name("cdna", "paper")))
    upsampling = sum(original["macs_by_layer"][f"enc{i}"] for i in (4, 5, 6))
    assert paper["macs_per_frame"] == original["macs_per_frame"] + upsampling * 7 // 9
    assert paper["macs_per_frame"] == pytest.approx(1.82e9, rel=0.01)
    for name in ("cdna", "dna", "stp", "raw", "diff"):
        big = macs_per_frame(build_model(ModelConfig.for_name(name, "paper")))["total"]
        small = macs_per_frame(build_model(ModelConfig.for_name(name, "small")))["total"]
        assert small <= big / 16, name


@pytest.mark.parametrize("name", ["cdna", "dna", "stp", "dna-gen", "cdna-faithful", "stp-faithful"])
def test_masks_are_per_pixel_distributions(name: str) -> None:
    model = tiny(name)
    frames, states, actions = sequence()
    out = model(frames, states, actions, return_masks=True, return_transforms=True)
    assert out.frames.shape == (3, 4, 3, 16, 16)
    torch.testing.assert_close(out.masks.sum(dim=2), torch.ones(3, 4, 16, 16))
    assert out.masks.min() >= 0
    assert out.frames.min() >= 0 and out.frames.max() <= 1  # convex combination of [0, 1] images


def test_mask_channel_counts_follow_the_original() -> None:
    assert tiny("cdna").num_masks == 12            # background, generated, 10 kernels
    assert tiny("cdna-faithful").num_masks == 11   # the 10th kernel has no mask
    assert tiny("dna").num_masks == 2              # background, DNA (no generated image)
    assert tiny("dna-gen").num_masks == 3


def _grads(model, frames, states, actions):
    model.zero_grad()
    out = model(frames, states, actions, num_ground_truth=1)
    (out.frames.square().mean() + out.states.square().mean()).backward()
    return {name: p.grad for name, p in model.named_parameters()}


@pytest.mark.parametrize("name", ["cdna", "dna", "stp", "raw", "diff", "dna-gen", "cdna-noskip", "stp-noaction"])
def test_gradients_reach_every_parameter(name: str) -> None:
    model = tiny(name)
    if name.startswith("stp"):  # zero-initialised affine weights: perturb so gradients flow to stp_hidden
        torch.nn.init.normal_(model.stp_affine.weight, std=1e-2)
    grads = _grads(model, *sequence())
    missing = [n for n, g in grads.items() if g is None or g.abs().sum() == 0]
    assert not missing


def test_faithful_cdna_gives_no_gradient_to_the_dropped_kernel() -> None:
    model = tiny("cdna-faithful")
    grads = _grads(model, *sequence())
    per_kernel = grads["cdna_kernels.weight"].view(10, 25, -1).abs().sum(dim=(1, 2))
    assert per_kernel[-1] == 0
    assert torch.all(per_kernel[:-1] > 0)
    fixed = _grads(tiny("cdna"), *sequence())["cdna_kernels.weight"].view(10, 25, -1).abs().sum(dim=(1, 2))
    assert torch.all(fixed > 0)


def test_stp_starts_at_identity() -> None:
    model = tiny("stp")
    out = model(*sequence(), return_transforms=True)
    identity = torch.tensor([[1.0, 0, 0], [0, 1.0, 0]])
    torch.testing.assert_close(out.transforms, identity.expand_as(out.transforms))


@pytest.mark.parametrize("iteration,count", [(0, 32), (6000, 17), (8000, 4), (9800, 1), (9900, 0), (20000, 0),
                                             (10**7, 0)])
def test_scheduled_sampling_counts(iteration: int, count: int) -> None:
    """docs/paper.md: 32 at 0, 17 at 6k, 4 at 8k, 0 from ~9.85k on (B = 32, k = 900)."""
    assert scheduled_sampling_count(iteration, 32, 900) == count


def test_scheduled_sampling_follows_the_formula() -> None:
    for iteration in range(0, 12000, 37):
        expected = round(32 * 900 / (900 + math.exp(iteration / 900)))
        assert scheduled_sampling_count(iteration, 32, 900) == expected


def test_scheduled_sampling_off_feeds_ground_truth() -> None:
    assert scheduled_sampling_count(123456, 32, -1) == 32


def test_scheduled_sampling_feeds_ground_truth_to_exactly_that_many_samples() -> None:
    model = tiny("cdna")
    frames, states, actions = sequence(batch=6, length=6)
    free = model(frames, states, actions, num_ground_truth=0).frames
    teacher = model(frames, states, actions, num_ground_truth=6).frames
    generator = torch.Generator().manual_seed(5)
    mixed = model(frames, states, actions, num_ground_truth=2, generator=generator).frames
    # Up to the first sampled step all three agree; after it, each sample follows one of the two.
    k = model.config.context_frames
    torch.testing.assert_close(free[:, :k], teacher[:, :k])
    step = k  # the first prediction whose input was sampled
    follows_truth = [torch.allclose(mixed[b, step], teacher[b, step]) for b in range(6)]
    follows_free = [torch.allclose(mixed[b, step], free[b, step]) for b in range(6)]
    assert sum(follows_truth) == 2 and sum(follows_free) == 4


def test_batched_rollout_equals_separate_rollouts_and_unshared_forward() -> None:
    for name in ("cdna", "dna", "stp", "raw", "diff"):
        model = tiny(name)
        frames = torch.rand(2, 3, 16, 16)
        states = torch.randn(2, 5)
        context_actions = torch.randn(1, 5)
        candidates = torch.randn(4, 3, 5)
        batched = model.rollout(frames, states, context_actions, candidates)
        chunked = model.rollout(frames, states, context_actions, candidates, chunk_size=3)
        torch.testing.assert_close(chunked.frames, batched.frames, rtol=1e-4, atol=1e-5)
        if batched.masks is not None:
            torch.testing.assert_close(chunked.masks, batched.masks, rtol=1e-4, atol=1e-5)
        for n in range(4):
            single = model.rollout(frames, states, context_actions, candidates[n:n + 1])
            torch.testing.assert_close(batched.frames[n:n + 1], single.frames, rtol=1e-4, atol=1e-5)
            torch.testing.assert_close(batched.states[n:n + 1], single.states, rtol=1e-4, atol=1e-5)
            if batched.masks is not None:
                torch.testing.assert_close(batched.masks[n:n + 1], single.masks, rtol=1e-4, atol=1e-5)
                torch.testing.assert_close(batched.transforms[n:n + 1], single.transforms, rtol=1e-4, atol=1e-5)
        # The shared-context rollout computes exactly what N unshared sequences do.
        seq_frames = torch.cat([frames[None].expand(4, -1, -1, -1, -1), torch.zeros(4, 3, 3, 16, 16)], dim=1)
        seq_actions = torch.cat([context_actions[None].expand(4, -1, -1), candidates], dim=1)
        with torch.no_grad():
            unshared = model(seq_frames, states[:1, None].expand(4, 5, 5), seq_actions)
        torch.testing.assert_close(batched.frames, unshared.frames[:, 1:], rtol=1e-4, atol=1e-5)


def test_noaction_ablation_ignores_actions_and_full_model_does_not() -> None:
    frames = torch.rand(2, 3, 16, 16)
    states = torch.randn(2, 5)
    ctx = torch.randn(1, 5)
    candidates = torch.randn(2, 3, 5)
    blind = tiny("cdna-noaction").rollout(frames, states, ctx, candidates)
    torch.testing.assert_close(blind.frames[0], blind.frames[1])
    full = tiny("cdna").rollout(frames, states, ctx, candidates)
    assert not torch.allclose(full.frames[0], full.frames[1])


def test_diff_ablation_adds_to_previous_frame_and_raw_is_an_image() -> None:
    frames, states, actions = sequence()
    raw = tiny("raw")(frames, states, actions)
    assert raw.frames.min() >= 0 and raw.frames.max() <= 1 and raw.masks is None
    model = tiny("diff")
    torch.nn.init.zeros_(model.enc7.weight)
    out = model(frames, states, actions, num_ground_truth=3)
    torch.testing.assert_close(out.frames, frames[:, :-1])  # zero difference: next = previous


def test_copy_baseline_repeats_the_last_context_frame() -> None:
    model = build_model(ModelConfig.for_name("copy", "small", image_size=16))
    frames, states, actions = sequence()
    out = model(frames, states, actions)
    k = model.config.context_frames
    assert torch.equal(out.frames[:, k - 1:], frames[:, k - 1:k].expand(-1, 5 - k, -1, -1, -1))
    roll = model.rollout(frames[0, :k], states[0, :k], actions[0, :k - 1], torch.randn(3, 4, 5))
    assert roll.frames.shape == (3, 4, 3, 16, 16) and torch.equal(roll.frames[2, 3], frames[0, k - 1])


def test_normalisation_lives_in_the_model() -> None:
    mean, std = (1.0, -2.0, 0.5, 3.0, 0.0), (2.0, 0.5, 1.0, 4.0, 10.0)
    plain = tiny("cdna")
    scaled = tiny("cdna", state_mean=mean, state_std=std, action_mean=mean, action_std=std)
    scaled.load_state_dict(plain.state_dict())
    m, s = torch.tensor(mean), torch.tensor(std)
    frames, states, actions = sequence()
    out_scaled = scaled(frames, states * s + m, actions * s + m)
    out_plain = plain(frames, states, actions)
    torch.testing.assert_close(out_scaled.frames, out_plain.frames)
    torch.testing.assert_close(out_scaled.states, out_plain.states * s + m)


@pytest.mark.parametrize("argument,change,message", [
    ("frames", lambda f, s, a: (f[:, :, :1], s, a), "frames must have images of shape"),
    ("frames", lambda f, s, a: (f[:, :2], s[:, :2], a[:, :1]), "more than context_frames"),
    ("frames", lambda f, s, a: ((f * 255).to(torch.uint8), s, a), "floating-point"),
    ("states", lambda f, s, a: (f, s[..., :4], a), "states must have size 5"),
    ("actions", lambda f, s, a: (f, s, a[:, :-1]), "actions must have size 4"),
    ("actions", lambda f, s, a: (f, s, a.index_fill(2, torch.tensor([0]), float("nan"))), "non-finite"),
    ("frames", lambda f, s, a: (f[0], s, a), "frames must have 5 dimensions"),
])
def test_bad_sequence_input_names_the_argument(argument, change, message) -> None:
    with pytest.raises(InputError, match=message):
        tiny("cdna")(*change(*sequence()))


def test_bad_rollout_input_names_the_argument() -> None:
    model = tiny("cdna")
    frames, states, ctx = torch.rand(2, 3, 16, 16), torch.randn(2, 5), torch.randn(1, 5)
    with pytest.raises(InputError, match="context_frames holds 1 frame"):
        model.rollout(frames[:1], states[:1], ctx[:0], torch.randn(2, 3, 5))
    with pytest.raises(InputError, match="actions must have size 5 in dimension 2"):
        model.rollout(frames, states, ctx, torch.randn(2, 3, 4))
    with pytest.raises(InputError, match="actions contains non-finite"):
        model.rollout(frames, states, ctx, torch.full((2, 3, 5), float("inf")))
    with pytest.raises(InputError, match="context_actions must have size 1 in dimension 0"):
        model.rollout(frames, states, torch.randn(2, 5), torch.randn(2, 3, 5))
    with pytest.raises(InputError, match="at least one candidate"):
        model.rollout(frames, states, ctx, torch.randn(0, 3, 5))
    with pytest.raises(InputError, match="num_ground_truth"):
        model(*sequence(), num_ground_truth=7)


@pytest.mark.parametrize("call,message", [
    (lambda: ModelConfig.for_name("cdnaa"), "unknown model 'cdnaa'"),
    (lambda: ModelConfig.for_name("cdna", "huge"), "unknown preset 'huge'"),
    (lambda: ModelConfig.for_name("cdna-nope"), "unknown model name suffix 'nope'"),
    (lambda: ModelConfig.for_name("dna-faithful"), "drop_last_transform"),
    (lambda: ModelConfig(image_size=60), "multiple of 8"),
    (lambda: ModelConfig(state_dim=3, state_std=(1.0, 0.0, 1.0)), "state_std must be above 0.0, got 0.0"),
    (lambda: ModelConfig.from_dict({"kind": "cdna", "colour": 1}), "unknown model config field"),
])
def test_bad_config_raises_input_error(call, message) -> None:
    with pytest.raises(InputError, match=message):
        call()


@pytest.mark.parametrize("name", ["cdna", "dna-gen", "stp-faithful", "raw-noskip", "diff-noaction", "copy"])
def test_config_names_and_json_round_trip(name: str) -> None:
    config = ModelConfig.for_name(name, "small", state_mean=(1, 2, 3, 4, 5))
    assert config.name == name
    assert ModelConfig.from_json(config.to_json()) == config


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu() -> None:
    model = tiny("cdna")
    frames, states, actions = sequence()
    cpu = model(frames, states, actions).frames
    gpu = model.cuda()(frames.cuda(), states.cuda(), actions.cuda()).frames.cpu()
    torch.testing.assert_close(gpu, cpu, rtol=1e-3, atol=1e-4)


def test_resize_convolution_is_nearest_upsampling_then_a_3x3_convolution() -> None:
    from vidpred_ros.model.layers import ResizeConv

    layer = ResizeConv(6)
    x = torch.randn(2, 6, 5, 7)
    reference = layer.conv(torch.nn.functional.interpolate(x, scale_factor=2, mode="nearest"))
    torch.testing.assert_close(layer(x), reference, rtol=0, atol=1e-5)
    last = layer(x.contiguous(memory_format=torch.channels_last))  # the layout is kept, the values the same
    assert last.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(last, reference, rtol=0, atol=1e-5)
    layer(x).square().sum().backward()  # the 3x3 kernel is what trains
    assert layer.conv.weight.grad is not None and layer.conv.weight.grad.abs().sum() > 0


@pytest.mark.parametrize("name", ["cdna", "dna", "stp", "cdna-deconv"])
def test_the_plain_baseline_computes_the_same_rollout(name: str) -> None:
    """``vidpred bench --baseline`` times a straightforward implementation; it must be the same function."""
    from vidpred_ros.model.plain import PlainPredictor

    torch.manual_seed(0)
    config = ModelConfig.for_name(name, "small", lstm_sizes=TINY, image_size=16)
    model = build_model(config).eval()
    plain = PlainPredictor(config).eval()
    plain.load_state_dict(model.state_dict())
    k, count, horizon = config.context_frames, 3, 4
    frames, states = torch.rand(k, 3, 16, 16), torch.randn(k, config.state_dim)
    context_actions, actions = torch.randn(k - 1, config.action_dim), torch.randn(count, horizon, config.action_dim)
    with torch.inference_mode():
        expected = model.rollout(frames, states, context_actions, actions).frames
        sequence_actions = torch.cat([context_actions[None].expand(count, -1, -1), actions], dim=1)
        assert expected.std() > 0.01
        for layout in (torch.contiguous_format, torch.channels_last):  # it runs in the model's layout
            plain.to(memory_format=layout)
            out = plain(frames[None].expand(count, -1, -1, -1, -1), states[:1].expand(count, -1), sequence_actions)
            assert out.shape == expected.shape
            torch.testing.assert_close(out, expected, rtol=0, atol=1e-5)


def test_a_rollout_in_channels_last_is_the_same_rollout() -> None:
    """The layout CPU inference runs in (``lay_out_for``): the same frames and states."""
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=32)).eval().lay_out_for("bf16")
    frames, states, context_actions = torch.rand(2, 3, 32, 32), torch.randn(2, 5), torch.randn(1, 5)
    actions = torch.randn(3, 4, 5)
    with torch.inference_mode():
        reference = model.rollout(frames, states, context_actions, actions)
        model.lay_out_for("fp32")
        last = model.rollout(frames, states, context_actions, actions)
    torch.testing.assert_close(last.frames, reference.frames, rtol=0, atol=1e-5)
    torch.testing.assert_close(last.states, reference.states, rtol=0, atol=1e-5)
    torch.testing.assert_close(last.masks, reference.masks, rtol=0, atol=1e-5)


def test_every_caller_gets_the_layout_of_its_precision(tmp_path) -> None:
    """Built, loaded or moved, a model's convolution weights are channels last on a CPU for fp32 (the served
    speed, for a Python caller too), NCHW for bf16; the choice survives moves and checkpoints save as ever."""
    from vidpred_ros.model.checkpoint import load_model, save_checkpoint

    def channels_last(model) -> bool:
        return model.enc0.weight.is_contiguous(memory_format=torch.channels_last) and \
            not model.enc0.weight.is_contiguous()

    config = ModelConfig.for_name("cdna", "small", lstm_sizes=TINY, image_size=16)
    model = build_model(config)
    assert channels_last(model) and channels_last(model.float().to("cpu"))
    assert model.lstm1.gates.weight.is_contiguous(memory_format=torch.channels_last)
    assert not channels_last(model.lay_out_for("bf16")) and not channels_last(model.to("cpu"))
    save_checkpoint(tmp_path / "m.safetensors", model)
    loaded = load_model(tmp_path / "m.safetensors")
    assert channels_last(loaded) and loaded.layout_precision == "fp32"
    torch.testing.assert_close(loaded.state_dict(), model.state_dict(), rtol=0, atol=0)
