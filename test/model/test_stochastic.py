"""Stochastic models (SV2P latents): the config, the posterior and its KL, samples from the prior, the
latent's place in time, rollouts of many samples, checkpoints."""

from pathlib import Path

import pytest
import torch
from torch.distributions import Normal, kl_divergence

from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model, save_checkpoint
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import build_model, kl_to_prior
from vidpred_ros.model.plain import PlainPredictor


def tiny(name: str, length: int = 6) -> torch.nn.Module:
    torch.manual_seed(0)
    config = ModelConfig.for_name(name, "small", image_size=16, posterior_frames=length)
    return build_model(config).eval()


def sequence(batch: int = 2, length: int = 6, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(batch, length, 3, 16, 16, generator=g), torch.randn(batch, length, 5, generator=g),
            torch.randn(batch, length - 1, 5, generator=g))


def test_names_parse_and_print_back() -> None:
    for name in ("cdna-sv2p", "dna-sv2p-tv", "stp-sv2p", "cdna-noskip-sv2p", "cdna-sv2p-global", "dna-sv2p-tv-global",
                 "cdna-sv2p-global-bn", "stp-sv2p-tv-heads", "cdna-sv2p-global-bn-heads"):
        config = ModelConfig.for_name(name, "small")
        assert config.stochastic and ModelConfig.for_name(config.name, "small") == config
    assert ModelConfig.for_name("cdna-sv2p", "small").latent_tower == ModelConfig.for_name("cdna-sv2p").latent_tower \
        == (32, 64, 64)
    assert ModelConfig.for_name("cdna-sv2p-tv", posterior_frames=10).latent_steps == 8
    assert not ModelConfig.for_name("cdna").stochastic
    # Without a latent there is no inference network: its settings do not tell two such models apart.
    assert ModelConfig.for_name("cdna", "small", latent_tower=(8, 16, 16), posterior_frames=8) == \
        ModelConfig.for_name("cdna", "small")
    with pytest.raises(InputError, match="latent_time_variant"):
        ModelConfig.for_name("cdna-tv")
    with pytest.raises(InputError, match=r"latent_global \('global'\) needs a latent"):
        ModelConfig.for_name("cdna-global")
    with pytest.raises(InputError, match=r"latent_batch_norm \('bn'\) needs a latent"):
        ModelConfig.for_name("cdna-bn")
    assert ModelConfig.for_name("cdna-sv2p-global", image_size=64).latent_side == 1
    assert ModelConfig.for_name("cdna-sv2p", image_size=64).latent_side == 8
    with pytest.raises(InputError, match=r"latent_heads \('heads'\) needs a latent"):
        ModelConfig.for_name("cdna-heads")
    with pytest.raises(InputError, match="copy baseline"):
        ModelConfig.for_name("copy-sv2p")
    with pytest.raises(InputError, match="posterior_frames=2 must be above context_frames"):
        ModelConfig.for_name("cdna-sv2p", posterior_frames=2)
    with pytest.raises(InputError, match="plain network"):
        PlainPredictor(ModelConfig.for_name("cdna-sv2p", "small"))


def test_kl_is_the_gaussians_kl_summed_over_the_latent() -> None:
    mean, logvar = torch.randn(3, 2, 4, 4), torch.randn(3, 2, 4, 4)
    expected = kl_divergence(Normal(mean, (0.5 * logvar).exp()), Normal(0.0, 1.0)).flatten(1).sum(1)
    torch.testing.assert_close(kl_to_prior(mean, logvar), expected)
    assert kl_to_prior(torch.zeros(1, 4), torch.zeros(1, 4)).item() == 0.0


@pytest.mark.parametrize("floor", [-5.0, -12.0])
def test_the_posterior_is_never_narrower_than_its_floor(floor: float) -> None:
    torch.manual_seed(0)
    model = build_model(ModelConfig.for_name("cdna-sv2p-global", "small", image_size=16, posterior_frames=6,
                                             latent_min_logvar=floor)).eval()
    frames, _, _ = sequence()
    with torch.no_grad():
        model.posterior.logvar.bias.fill_(-30.0)  # asks for a narrower posterior than the floor allows
        _, logvar = model.posterior(frames)
        assert torch.equal(logvar, torch.full_like(logvar, floor))
        model.posterior.logvar.bias.fill_(floor + 3.0)
        assert model.posterior(frames)[1].min() > floor
    with pytest.raises(InputError, match="latent_min_logvar"):
        ModelConfig.for_name("cdna-sv2p", "small", latent_min_logvar=1.0)


@pytest.mark.parametrize("name", ["cdna-sv2p", "dna-sv2p-tv", "stp-sv2p", "cdna-sv2p-global"])
def test_the_posterior_reads_the_whole_sequence_and_trains(name: str) -> None:
    model = tiny(name).train()
    frames, states, actions = sequence()
    out = model(frames, states, actions, latent="posterior", generator=torch.Generator().manual_seed(0))
    steps, side = model.config.latent_steps, model.config.latent_side
    assert out.latent_mean.shape == out.latent_logvar.shape == (2, steps, side, side)
    assert out.latent_logvar.min() >= model.config.latent_min_logvar == -5.0  # SV2P's floor
    (out.frames.square().mean() + kl_to_prior(out.latent_mean, out.latent_logvar).mean()).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.posterior.parameters())
    # The last frame is read: another future gives another posterior.
    other = frames.clone()
    other[:, -1] = 1 - other[:, -1]
    with torch.no_grad():
        again = model(other, states, actions, latent="posterior", generator=torch.Generator().manual_seed(0))
    assert not torch.allclose(again.latent_mean, out.latent_mean)
    with pytest.raises(InputError, match="posterior_frames=6"):
        model(frames[:, :5], states[:, :5], actions[:, :4], latent="posterior")
    with pytest.raises(InputError, match="latent must be"):
        model(frames, states, actions, latent="prior")


def test_the_posterior_mean_is_the_latent_without_noise() -> None:
    model = tiny("cdna-sv2p-global")
    frames, states, actions = sequence()
    with torch.no_grad():
        quiet = model(frames, states, actions, latent="posterior_mean", generator=torch.Generator().manual_seed(0))
        given = model(frames, states, actions, latent=quiet.latent_mean)
        noisy = model(frames, states, actions, latent="posterior", generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(quiet.frames, given.frames, rtol=0, atol=0)
    torch.testing.assert_close(quiet.latent_mean, noisy.latent_mean, rtol=0, atol=0)  # the same posterior
    assert (quiet.frames - noisy.frames).abs().max() > 1e-4


@pytest.mark.parametrize("name", ["cdna-sv2p-global-bn", "dna-sv2p-tv-bn"])
def test_batch_normalised_means_cannot_collapse_and_keep_their_statistics(name: str, tmp_path: Path) -> None:
    """Over a training batch the posterior's means have mean 0 and variance 1 in every channel, even where
    the inference network sends nearly one constant; at test time they use the running statistics, which a
    checkpoint keeps."""
    model = tiny(name).train()
    frames, _, _ = sequence(batch=8)
    mean, _ = model.posterior(frames)
    per_channel = mean.transpose(0, 1).flatten(1)
    torch.testing.assert_close(per_channel.mean(1), torch.zeros(len(per_channel)), rtol=0, atol=1e-5)
    torch.testing.assert_close(per_channel.var(1, unbiased=False), torch.ones(len(per_channel)), rtol=0, atol=1e-3)
    with torch.no_grad():
        model.posterior.mean.weight.mul_(0.03)  # means a hundred times closer together than fresh ones
        model.posterior.mean.bias.fill_(5.0)
        spread = model.posterior(frames)[0].transpose(0, 1).flatten(1).var(1, unbiased=False)
    assert spread.min() > 0.9
    norm = model.posterior.mean_norm
    assert norm.num_batches_tracked == 2 and not torch.equal(norm.running_var, torch.ones_like(norm.running_var))
    save_checkpoint(tmp_path / "m.safetensors", model)
    loaded = load_model(tmp_path / "m.safetensors")
    assert loaded.config.name == name
    torch.testing.assert_close(loaded.posterior.mean_norm.running_var, norm.running_var)
    model.eval()
    with torch.no_grad():
        torch.testing.assert_close(loaded.posterior(frames)[0], model.posterior(frames)[0])


def test_the_context_steps_do_not_see_the_latent_and_the_future_does() -> None:
    model = tiny("cdna-sv2p")
    frames, states, actions = sequence()
    with torch.no_grad():
        a = model(frames, states, actions, latent=torch.zeros(2, 1, 2, 2))
        b = model(frames, states, actions, latent=torch.full((2, 1, 2, 2), 3.0))
    context = model.config.context_frames
    torch.testing.assert_close(a.frames[:, :context - 1], b.frames[:, :context - 1], rtol=0, atol=0)
    assert (a.frames[:, context - 1:] - b.frames[:, context - 1:]).abs().amax(dim=(2, 3, 4)).min() > 1e-4


def test_a_global_latent_is_one_vector_that_every_position_sees() -> None:
    """Its posterior pools the image into one value per channel, a map is refused, and the one value moves
    every predicted step's frame (the context's stay as they were)."""
    model = tiny("cdna-sv2p-global", length=6)
    frames, states, actions = sequence()
    out = model(frames, states, actions, latent="posterior", generator=torch.Generator().manual_seed(0))
    assert out.latent_mean.shape == (2, 1, 1, 1)
    with pytest.raises(InputError, match="latent"):
        model(frames, states, actions, latent=torch.zeros(2, 1, 2, 2))
    with torch.no_grad():
        a = model(frames, states, actions, latent=torch.zeros(2, 1, 1, 1))
        b = model(frames, states, actions, latent=torch.full((2, 1, 1, 1), 3.0))
    context = model.config.context_frames
    torch.testing.assert_close(a.frames[:, :context - 1], b.frames[:, :context - 1], rtol=0, atol=0)
    assert (a.frames[:, context - 1:] - b.frames[:, context - 1:]).abs().amax(dim=(2, 3, 4)).min() > 1e-4


@pytest.mark.parametrize(("name", "heads"), [
    ("cdna-sv2p-global-heads", {"latent_transforms", "latent_pixels", "latent_masks"}),
    ("dna-sv2p-heads", {"latent_pixels", "latent_masks"}),  # its kernels are per-pixel channels
    ("stp-sv2p-tv-heads", {"latent_transforms", "latent_pixels", "latent_masks"}),
])
def test_latent_heads_start_silent_and_then_reach_the_heads_without_the_trunk(name: str, heads: set[str]) -> None:
    """The heads' latent weights start at zero: the model predicts as the one without them. Once they are
    not zero, the latent moves the prediction with its path into the trunk cut: the heads read it."""
    model = tiny(name)
    without = build_model(ModelConfig.for_name(name.removesuffix("-heads"), "small", image_size=16,
                                               posterior_frames=6)).eval()
    assert {n.split(".")[0] for n in model.state_dict()} - {n.split(".")[0] for n in without.state_dict()} == heads
    without.load_state_dict(model.state_dict(), strict=False)
    frames, states, actions = sequence()
    shape = (2, model.config.latent_steps * model.config.latent_channels, *[model.config.latent_side] * 2)
    latent = torch.randn(shape, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        torch.testing.assert_close(model(frames, states, actions, latent=latent).frames,
                                   without(frames, states, actions, latent=latent).frames, rtol=0, atol=0)
        model.latent_in.weight.zero_()
        for head in heads:
            getattr(model, head).weight.normal_(0.0, 0.5, generator=torch.Generator().manual_seed(2))
        a = model(frames, states, actions, latent=latent)
        b = model(frames, states, actions, latent=latent + 1.0)
    context = model.config.context_frames
    torch.testing.assert_close(a.frames[:, :context - 1], b.frames[:, :context - 1], rtol=0, atol=0)
    assert (a.frames[:, context - 1:] - b.frames[:, context - 1:]).abs().amax(dim=(2, 3, 4)).min() > 1e-4


def test_a_time_variant_latent_acts_from_its_own_step_on() -> None:
    model = tiny("cdna-sv2p-tv")
    frames, states, actions = sequence()
    latent = torch.randn(2, 4, 2, 2, generator=torch.Generator().manual_seed(1))
    changed = latent.clone()
    changed[:, 2] += 2.0  # the latent of the third predicted step
    with torch.no_grad():
        a = model(frames, states, actions, latent=latent)
        b = model(frames, states, actions, latent=changed)
    first = model.config.context_frames - 1 + 2  # the output index of that step
    torch.testing.assert_close(a.frames[:, :first], b.frames[:, :first], rtol=0, atol=0)
    assert (a.frames[:, first] - b.frames[:, first]).abs().max() > 1e-4


def test_prior_draws_follow_the_generator() -> None:
    model = tiny("cdna-sv2p")
    frames, states, actions = sequence()
    with torch.no_grad():
        runs = [model(frames, states, actions, generator=torch.Generator().manual_seed(s)).frames for s in (0, 0, 1)]
    torch.testing.assert_close(runs[0], runs[1], rtol=0, atol=0)
    assert not torch.allclose(runs[0], runs[2])


@pytest.mark.parametrize("name", ["cdna-sv2p", "cdna-sv2p-tv", "cdna-sv2p-global"])
def test_a_rollout_imagines_samples_of_every_candidate(name: str) -> None:
    model = tiny(name)
    frames, states, actions = sequence(batch=1, length=6)
    context = model.config.context_frames
    candidates = torch.randn(3, 7, 5, generator=torch.Generator().manual_seed(2))  # longer than training's
    out = model.rollout(frames[0, :context], states[0, :context], actions[0, :context - 1], candidates, samples=4,
                        generator=torch.Generator().manual_seed(0))
    assert out.samples == 4 and out.frames.shape == (12, 7, 3, 16, 16) and out.by_sample().shape[:2] == (3, 4)
    spread = out.by_sample().std(dim=1).mean(dim=(0, 2, 3, 4))  # per step
    assert spread.min() > 0  # samples of one candidate differ
    chunked = model.rollout(frames[0, :context], states[0, :context], actions[0, :context - 1], candidates,
                            samples=4, chunk_size=2, generator=torch.Generator().manual_seed(0))
    assert chunked.samples == 4 and chunked.frames.shape == out.frames.shape
    # One sample of one candidate is the sequence the network computes unshared from the same draws.
    single = model.rollout(frames[0, :context], states[0, :context], actions[0, :context - 1], candidates[:1],
                           generator=torch.Generator().manual_seed(5))
    seq_frames = torch.cat([frames[:, :context], torch.zeros(1, 7, 3, 16, 16)], dim=1)
    seq_actions = torch.cat([actions[:, :context - 1], candidates[:1]], dim=1)
    with torch.no_grad():
        unshared = model(seq_frames, states[:1, :1].expand(1, context + 7, 5), seq_actions,
                         generator=torch.Generator().manual_seed(5))
    torch.testing.assert_close(single.frames, unshared.frames[:, context - 1:], rtol=1e-4, atol=1e-5)
    with pytest.raises(InputError, match="samples must be a positive integer"):
        model.rollout(frames[0, :context], states[0, :context], actions[0, :context - 1], candidates, samples=0)


def test_a_deterministic_model_answers_one_sample() -> None:
    model = tiny("cdna")
    frames, states, actions = sequence(batch=1)
    out = model.rollout(frames[0, :2], states[0, :2], actions[0, :1], torch.randn(3, 4, 5), samples=8)
    assert out.samples == 1 and out.frames.shape[0] == 3


def test_a_stochastic_checkpoint_says_so_and_reloads_exactly(tmp_path: Path) -> None:
    model = tiny("dna-sv2p-tv")
    save_checkpoint(tmp_path / "m.safetensors", model)
    loaded = load_model(tmp_path / "m.safetensors")
    assert loaded.config == model.config and loaded.config.stochastic and loaded.config.name == "dna-sv2p-tv"
    frames, states, actions = sequence()
    with torch.no_grad():
        a = model(frames, states, actions, generator=torch.Generator().manual_seed(3))
        b = loaded(frames, states, actions, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(a.frames, b.frames, rtol=1e-5, atol=1e-6)
