"""The trainer: losses, deterministic resume, divergence, checkpoints, DDP, evaluation and pictures."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import build_model
from vidpred_ros.train.claims import ClaimsReport, claims_table
from vidpred_ros.train.config import TrainConfig
from vidpred_ros.train.evaluate import ONE_WINDOW_PER_EPISODE, EvalOptions, evaluate, metrics_table, plot_metrics
from vidpred_ros.train.loop import (
    LATENT_HEAD_PATH,
    LATENT_PATH,
    TrainingError,
    batch_indices,
    parameter_groups,
    sequence_loss,
    train,
)
from vidpred_ros.train.metrics import best_mean_worst, psnr
from vidpred_ros.typed_json import load

BASE = {"model": "cdna", "preset": "small", "iterations": 4, "batch_size": 4, "val_every": 2, "val_batches": 1,
        "checkpoint_every": 2, "log_every": 1, "image_every": 2, "val_fraction": 0.3, "threads": 1}


def config(tmp_path: Path, shards: Path, **overrides) -> TrainConfig:
    return TrainConfig(**{**BASE, "data": str(shards), "out": str(tmp_path / "run"), **overrides})


def test_config_from_yaml_and_overrides(tmp_path: Path) -> None:
    path = tmp_path / "run.yaml"
    path.write_text("model: dna\nbatch_size: 8\n")
    loaded = TrainConfig.load(path, ["lr=0.0005", "bf16=false"])
    assert (loaded.model, loaded.batch_size, loaded.lr, loaded.bf16, loaded.schedule_k) == ("dna", 8, 5e-4, False, 900)
    with pytest.raises(InputError, match=r"unknown training setting\(s\) \['colour'\]"):
        TrainConfig.load(path, ["colour=1"])
    with pytest.raises(InputError, match="training setting batch_size='many': must be an integer"):
        TrainConfig.load(None, ["batch_size=many"])
    with pytest.raises(InputError, match="training setting iterations=0: must be at least 1"):
        TrainConfig.load(None, ["iterations=0"])
    assert TrainConfig.load(None, ["lr=1e-3"]).lr == 1e-3  # YAML reads 1e-3 as a string
    with pytest.raises(InputError, match="must be below sequence_length"):
        TrainConfig.load(None, ["context_frames=10"])


def test_paper_defaults() -> None:
    c = TrainConfig()
    assert (c.lr, c.batch_size, c.sequence_length, c.context_frames, c.schedule_k, c.state_loss_weight,
            c.iterations) == (1e-3, 32, 10, 2, 900, 1e-4, 100_000)


def test_data_order_is_a_pure_function_of_step() -> None:
    epoch = np.concatenate([batch_indices(s, 4, 10, seed=3) for s in range(5)])
    assert sorted(epoch[:10]) == list(range(10)) and sorted(epoch[10:20]) == list(range(10))
    assert np.array_equal(batch_indices(3, 4, 10, seed=3), epoch[12:16])


def test_sequence_loss_is_the_originals() -> None:
    class Out:
        frames = torch.zeros(2, 9, 3, 4, 4)
        states = torch.zeros(2, 9, 5)
    frames, states = torch.ones(2, 10, 3, 4, 4), torch.full((2, 10, 5), 2.0)
    loss, image, state, kl = sequence_loss(Out, frames, states, context=2, state_weight=1e-4, kl_weight=0.5)
    assert image.item() == 1.0 and state.item() == 4.0 and loss.item() == pytest.approx(1 + 4e-4)
    assert kl.item() == 0.0  # no posterior, no KL term


def test_resume_continues_exactly(tmp_path: Path, tiny_shards: Path) -> None:
    straight = train(config(tmp_path / "a", tiny_shards), progress=False)
    assert straight.steps == 4
    killed = train(config(tmp_path / "b", tiny_shards, iterations=2), progress=False)
    assert killed.steps == 2
    resumed = train(config(tmp_path / "b", tiny_shards), resume=True, progress=False)
    assert resumed.trained_steps == 2
    a = load_model(tmp_path / "a" / "run" / "checkpoints" / "step-00000004" / "model.safetensors").state_dict()
    b = load_model(tmp_path / "b" / "run" / "checkpoints" / "step-00000004" / "model.safetensors").state_dict()
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=0, atol=0)
    run = tmp_path / "a" / "run"
    assert (run / "checkpoints" / "last").read_text().strip() == "step-00000004"
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["last", "step-00000002", "step-00000004"]
    assert list((run / "tensorboard").iterdir())
    assert json.loads((run / "config.json").read_text())["model"] == "cdna"
    assert len(straight.last_val.psnr) == 8 and straight.samples_per_s > 0
    with pytest.raises(InputError, match="already holds checkpoints"):
        train(config(tmp_path / "a", tiny_shards), progress=False)


def test_the_latent_phases_follow_sv2p() -> None:
    phases = TrainConfig(latent_prior_steps=2, latent_posterior_steps=2, kl_anneal_steps=4, kl_weight=0.01)
    assert [phases.latent_phase(s) for s in (0, 1, 2, 3)] == [(None, 0.0)] * 2 + [("posterior", 0.0)] * 2
    assert [phases.latent_phase(s)[1] for s in (4, 5, 7, 50)] == pytest.approx([0.0025, 0.005, 0.01, 0.01])
    assert TrainConfig(latent_prior_steps=0, latent_posterior_steps=0, kl_anneal_steps=0).latent_phase(0) == \
        ("posterior", 1e-3)
    default = TrainConfig()
    assert (default.latent_prior_steps, default.latent_posterior_steps, default.kl_weight) == (25_000, 25_000, 1e-3)
    assert default.latent_posterior_noise
    with pytest.raises(InputError, match=r"latent_channels=4 needs a stochastic model \(-sv2p\), got model='cdna'"):
        TrainConfig(model="cdna", latent_channels=4)
    quiet = TrainConfig(latent_prior_steps=1, latent_posterior_steps=2, kl_anneal_steps=2, kl_weight=0.01,
                        latent_posterior_noise=False)
    # Phase 2 reads the posterior's mean alone; phase 3's KL term needs its noise back.
    assert [quiet.latent_phase(s) for s in (0, 1, 2, 3)] == \
        [(None, 0.0), ("posterior_mean", 0.0), ("posterior_mean", 0.0), ("posterior", 0.005)]


def two_futures(sequences: int) -> tuple[torch.Tensor, ...]:
    """One context (a still square), two futures (it slides left or right) the actions do not tell apart:
    the case a deterministic model can only blur."""
    frames = torch.zeros(sequences, 6, 3, 16, 16)
    for b in range(sequences):
        side = 1 if b % 2 else -1
        for t in range(6):
            x = 6 + side * max(t - 1, 0)
            frames[b, t, :, 6:10, x:x + 4] = 1.0
    return frames, torch.zeros(sequences, 6, 5), torch.zeros(sequences, 5, 5)


def test_the_latent_learns_what_the_context_cannot_tell() -> None:
    """Through SV2P's three phases, the samples from the prior split into the two futures: the best of
    eight is sharp where the mean blurs, and the KL keeps the latent to a few nats (one bit would do)."""
    torch.manual_seed(0)
    model = build_model(ModelConfig.for_name("cdna-sv2p", "small", image_size=16, posterior_frames=6)).train()
    phases = TrainConfig(latent_prior_steps=10, latent_posterior_steps=50, kl_anneal_steps=50, kl_weight=1e-3)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    frames, states, actions = two_futures(8)
    for step in range(150):
        latent, kl_weight = phases.latent_phase(step)
        out = model(frames, states, actions, num_ground_truth=2, latent=latent,
                    generator=torch.Generator().manual_seed(step))
        loss, _, _, kl = sequence_loss(out, frames, states, 2, 0.0, kl_weight)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert 0.3 < kl.item() < 5.0
    model.eval()
    generator = torch.Generator().manual_seed(1)
    with torch.no_grad():
        scores = torch.stack([psnr(model(frames, states, actions, num_ground_truth=2, generator=generator)
                                   .frames[:, 1:], frames[:, 2:]) for _ in range(8)], dim=1)
    picked = best_mean_worst(scores)
    assert (picked["best"].mean(0) > picked["mean"].mean(0) + 10.0).all()
    # The latent inferred from a sequence's own future gives that future; the one inferred from its
    # neighbour's, the other future (what `eval` reports as "PSNR other's posterior").
    with torch.no_grad():
        latents = model.posterior(frames)[0]
        own, other = (psnr(model(frames, states, actions, num_ground_truth=2, latent=z).frames[:, 1:], frames[:, 2:])
                      .mean().item() for z in (latents, latents.roll(1, 0)))
    assert own > other + 10.0, (own, other)


@pytest.mark.parametrize("name", ["cdna", "cdna-sv2p-global", "cdna-sv2p-heads"])
def test_the_latent_path_steps_at_its_own_learning_rate(name: str) -> None:
    """Adam's first step moves every parameter with a gradient by its group's rate: the inference network's
    and the latent's weights into the trunk (and heads) by lr x latent_lr_scale, the rest's by lr; a
    deterministic model has one group."""
    torch.manual_seed(0)
    model = build_model(ModelConfig.for_name(name, "small", image_size=16, posterior_frames=6)).train()
    settings = TrainConfig(lr=1e-3, latent_lr_scale=20.0)
    groups = parameter_groups(model, settings)
    assert len(groups) == (2 if model.config.stochastic else 1)
    assert sum(len(g["params"]) for g in groups) == len(list(model.parameters()))
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    optimizer = torch.optim.Adam(groups, lr=settings.lr)
    frames, states, actions = two_futures(4)
    out = model(frames, states, actions, num_ground_truth=2, latent="posterior",
                generator=torch.Generator().manual_seed(0))
    sequence_loss(out, frames, states, 2, 0.0, 0.0)[0].backward()
    optimizer.step()
    moved = {n: (p.detach() - before[n]).abs().max().item() for n, p in model.named_parameters()}
    tower = [v for n, v in moved.items() if n.startswith("posterior.")]
    trunk = [v for n, v in moved.items() if not n.startswith(LATENT_PATH)]
    assert max(trunk) == pytest.approx(1e-3, rel=1e-3)
    if model.config.stochastic:
        assert max(tower) == pytest.approx(2e-2, rel=1e-3)
        assert moved["latent_in.weight"] == pytest.approx(2e-2, rel=1e-3)
    heads = [n for n in moved if n.startswith(LATENT_HEAD_PATH)]
    assert len(heads) == (3 if model.config.latent_heads else 0)  # the kernels, generated pixels, masks
    assert all(moved[n] == pytest.approx(2e-2, rel=1e-3) for n in heads), {n: moved[n] for n in heads}


def test_a_stochastic_model_trains_in_phases_and_resumes_exactly(tmp_path: Path, tiny_shards: Path) -> None:
    settings = {"model": "cdna-sv2p", "iterations": 6, "latent_prior_steps": 2, "latent_posterior_steps": 2,
                "kl_anneal_steps": 2, "kl_weight": 0.01, "latent_min_logvar": -8.0, "latent_channels": 2}
    straight = train(config(tmp_path / "a", tiny_shards, **settings), progress=False)
    train(config(tmp_path / "b", tiny_shards, **{**settings, "iterations": 3}), progress=False)

    def weights(run: Path, step: int) -> dict[str, torch.Tensor]:
        return load_model(run / "run" / "checkpoints" / f"step-{step:08d}" / "model.safetensors").state_dict()

    # Phase 1 (steps 0-1) leaves the inference network as it started; phase 2 trains it.
    at2, at3 = weights(tmp_path / "b", 2), weights(tmp_path / "b", 3)
    trained_config = load_model(tmp_path / "b" / "run" / "checkpoints" / "step-00000002" / "model.safetensors").config
    torch.manual_seed(0)  # the run's seed: its weights as they started
    fresh = build_model(trained_config).state_dict()
    posterior = [n for n in at2 if n.startswith("posterior.")]
    assert posterior and all(torch.equal(at2[n], fresh[n]) for n in posterior)
    assert not all(torch.equal(at3[n], at2[n]) for n in posterior)
    train(config(tmp_path / "b", tiny_shards, **settings), resume=True, progress=False)
    for name, value in weights(tmp_path / "a", 6).items():
        torch.testing.assert_close(weights(tmp_path / "b", 6)[name], value, rtol=0, atol=0)
    steps = tmp_path / "a" / "run" / "checkpoints"
    model = load_model(steps / "step-00000006" / "model.safetensors")
    assert model.config.stochastic and model.config.posterior_frames == 10 and straight.last_val.psnr
    assert model.config.latent_min_logvar == -8.0 and model.config.latent_channels == 2


def test_divergence_stops_and_keeps_the_last_good_checkpoint(tmp_path: Path, tiny_shards: Path) -> None:
    # Adam's first step moves every weight by about lr: the difference model's output overflows.
    with pytest.raises(TrainingError, match=r"loss became (nan|inf) at step 1; .*step-00000001"):
        train(config(tmp_path, tiny_shards, model="diff", lr=1e30, checkpoint_every=1), progress=False)
    assert sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir()) == ["last", "step-00000001"]


@pytest.mark.parametrize("model,port", [("cdna", 29517), ("cdna-sv2p", 29518)])
def test_two_process_ddp_on_cpu(tmp_path: Path, tiny_shards: Path, model: str, port: int) -> None:
    """A stochastic model's inference network sits out phase 1 (steps 0-1) and trains after it."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", str(port),
               "-m", "vidpred_ros.cli", "train", "--data", str(tiny_shards), "--out", str(tmp_path / "ddp"),
               "--quiet", "--json"] + [f"{k}={v}" for k, v in {**BASE, "model": model}.items()] + \
        ["latent_prior_steps=2", "latent_posterior_steps=1", "kl_anneal_steps=1"]
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout[result.stdout.index("{"):])
    assert summary["world_size"] == 2 and summary["steps"] == 4
    assert (tmp_path / "ddp" / "checkpoints" / "step-00000004" / "model.safetensors").is_file()


def test_evaluation_and_pictures(tmp_path: Path, tiny_shards: Path) -> None:
    train(config(tmp_path, tiny_shards, iterations=2), progress=False)
    checkpoint = tmp_path / "run" / "checkpoints" / "step-00000002" / "model.safetensors"
    results = evaluate(checkpoint, [tiny_shards], EvalOptions(horizon=10))
    group = results.groups["seen"]
    assert group.sequences == 8 and len(group.model.psnr) == 10 and len(group.copy.ssim) == 10
    # --stride 3: windows at frames 0, 3, 6 and 9 of each 21-frame push (12 frames each)
    assert evaluate(checkpoint, [tiny_shards], EvalOptions(horizon=10, stride=3)).groups["seen"].sequences == 32
    assert "PSNR model" in metrics_table(results)
    plot_metrics(results, tmp_path / "curves.png")
    assert Image.open(tmp_path / "curves.png").size[0] > 500
    from vidpred_ros.cli import main
    for suffix in ("gif", "mp4"):
        out = tmp_path / f"pred.{suffix}"
        assert main(["predict", "--checkpoint", str(checkpoint), "--data", str(tiny_shards), "--episode", "1",
                     "--horizon", "6", "--out", str(out)]) == 0
        assert out.stat().st_size > 1000
    with pytest.raises(InputError, match="context 2 \\+ horizon 30"):
        evaluate(checkpoint, [tiny_shards], EvalOptions(horizon=30))


def test_evaluation_of_samples_beside_a_reference(tmp_path: Path, tiny_shards: Path) -> None:
    train(config(tmp_path / "s", tiny_shards, model="cdna-sv2p", iterations=2, latent_prior_steps=0,
                 latent_posterior_steps=1, kl_anneal_steps=1), progress=False)
    train(config(tmp_path / "d", tiny_shards, iterations=2), progress=False)
    stochastic, deterministic = (tmp_path / name / "run" / "checkpoints" / "step-00000002" / "model.safetensors"
                                 for name in ("s", "d"))
    options = EvalOptions(horizon=8, samples=6, reference=str(deterministic))
    results = evaluate(stochastic, [tiny_shards], options)
    group = results.groups["seen"]
    sampled = group.samples
    assert sampled.samples == 6 and results.reference_model == "cdna"
    for metric in (sampled.psnr, sampled.ssim):
        assert all(b >= m >= w for b, m, w in zip(metric["best"], metric["mean"], metric["worst"], strict=True))
        assert metric["best"][-1] > metric["worst"][-1]  # the samples differ
    assert len(sampled.spread) == 8 and all(v > 0 for v in sampled.spread) and sum(sampled.rank_histogram) == 8
    assert -1 <= sampled.spread_error_correlation <= 1 and 0 <= sampled.truth_outside <= 1
    # The reference is scored on the same windows as it scores on its own.
    alone = evaluate(deterministic, [tiny_shards], EvalOptions(horizon=8, samples=3)).groups["seen"]
    assert group.reference == alone.model
    # A deterministic model has one future: best, mean and worst are it, as a plain evaluation scores it.
    assert alone.samples.samples == 1 and alone.samples.spread == (0.0,) * 8
    for kind in ("best", "mean", "worst"):
        assert alone.samples.psnr[kind] == pytest.approx(alone.model.psnr, abs=1e-3)
    # The latent the inference network reads from each window's recorded future, scored as the samples are.
    model = load_model(stochastic)
    windows = ShardDataset(tiny_shards, 10, "all", stride=ONE_WINDOW_PER_EPISODE, objects="seen")
    batch = windows.batch(np.arange(len(windows)))
    with torch.no_grad():
        latents = model.posterior(batch["frames"])[0]
        for inferred_from, measured in ((latents, sampled.posterior_psnr),
                                        (latents.roll(1, 0), sampled.other_posterior_psnr)):  # the window before's
            inferred = model(batch["frames"], batch["states"], batch["actions"], latent=inferred_from)
            expected = psnr(inferred.frames[:, 1:].clamp(0, 1), batch["frames"][:, 2:]).mean(0)
            assert measured == pytest.approx(expected.tolist(), abs=1e-3)
    assert alone.samples.posterior_psnr is None  # no latent
    assert evaluate(stochastic, [tiny_shards], EvalOptions(horizon=6, samples=2)).groups["seen"].samples \
        .posterior_psnr is None  # the inference network reads 10 frames, not 8
    table = metrics_table(results)
    assert "PSNR best-of-6" in table and "PSNR reference" in table and "rank histogram" in table
    assert "PSNR posterior" in table and "PSNR other's posterior" in table
    plot_metrics(results, tmp_path / "samples.png")
    assert Image.open(tmp_path / "samples.png").size[0] > 500


def test_claims_compare_a_stochastic_model_with_its_deterministic_one(capsys, tmp_path: Path,
                                                                    tiny_shards: Path) -> None:
    from vidpred_ros.cli import main
    from vidpred_ros.train.claims import deterministic_counterpart

    assert deterministic_counterpart("dna-noskip-sv2p-tv") == "dna-noskip"
    args = ["claims", "--train", str(tiny_shards), "--test", str(tiny_shards), "--out", str(tmp_path / "claims"),
            "--models", "cdna-sv2p,cdna", "--horizon", "10", "--samples", "4", "--quiet", "--json"] + \
        [f"{k}={v}" for k, v in BASE.items() if k not in ("model",)] + \
        ["iterations=2", "latent_prior_steps=0", "latent_posterior_steps=1", "kl_anneal_steps=1"]
    assert main(args) == 0
    report = load(ClaimsReport, json.loads(capsys.readouterr().out), "claims JSON")
    assert list(report.results) == ["cdna-sv2p", "cdna"]
    stochastic = report.results["cdna-sv2p"]
    assert stochastic.reference.endswith("cdna/checkpoints/step-00000002/model.safetensors")
    assert stochastic.groups["seen"].reference == report.results["cdna"].groups["seen"].model
    claims = [t.claim for t in report.targets]
    for phrase in ("the best of 4 beats cdna at steps 5-10", "the mean of 4 stays near cdna",
                   "samples spread where the prediction errs", "the truth lies among the samples"):
        assert any(phrase in c for c in claims), phrase
    assert "best of 4" in claims_table(report)


def test_claims_command_trains_and_compares(capsys, tmp_path: Path, tiny_shards: Path) -> None:
    from vidpred_ros.cli import main
    args = ["claims", "--train", str(tiny_shards), "--test", str(tiny_shards), "--out", str(tmp_path / "claims"),
            "--models", "cdna,raw,cdna-noaction", "--horizon", "10", "--plot", str(tmp_path / "claims.png"),
            "--quiet"] + [f"{k}={v}" for k, v in BASE.items() if k not in ("model",)] + ["iterations=2"]
    assert main(args) == 0
    table = capsys.readouterr().out
    rows, claims = table.split("\n\n")
    assert [line.split()[0] for line in rows.splitlines()[2:]] == ["cdna", "raw", "cdna-noaction", "copy"]
    assert "cdna beats copy-last-frame at every step (seen)" in claims and "cdna without actions" in claims
    assert "beats raw (seen): mean PSNR gap" in claims and "background mask on static pixels" in claims
    assert (tmp_path / "claims.png").stat().st_size > 10_000
    assert main(args + ["--json"]) == 0  # finished runs are not trained again
    report = load(ClaimsReport, json.loads(capsys.readouterr().out), "claims JSON")
    assert set(report.results) == {"cdna", "raw", "cdna-noaction"} and report.plot == str(tmp_path / "claims.png")
    assert all(isinstance(t.met, bool) for t in report.targets)
    assert claims.strip() == claims_table(report).split("\n\n")[1]


def test_fidelity_of_a_model_that_copies_through_its_background_mask(tiny_shards: Path) -> None:
    """All mask weight on the background: static pixels fully copied, no motion under any action set."""
    from vidpred_ros.data.dataset import ShardDataset
    from vidpred_ros.model import ModelConfig, build_model
    from vidpred_ros.train.evaluate import ACTION_SETS, model_metrics

    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16)).eval()
    with torch.no_grad():
        model.mask_logits.weight.zero_()
        model.mask_logits.bias.copy_(torch.tensor([30.0] + [0.0] * (model.num_masks - 1)))
    data = ShardDataset(tiny_shards, 8, "all", stride=10**9)
    _, result = model_metrics(model, data, context=2, batch_size=4, device=torch.device("cpu"))
    for kind in ACTION_SETS:
        assert max(result.motion_energy[kind]) < 1e-6
    assert result.background_static > 0.999 and result.copy_static > 0.999
    assert result.mask_nyquist < 1e-6
    assert len(result.action_psnr["zero"]) == 6


@pytest.mark.parametrize("name", ["cdna", "cdna-sv2p-noaction"])
def test_the_recorded_pass_scores_the_model_as_its_own_pass_does(tiny_shards: Path, name: str) -> None:
    """The counterfactual pass under the recorded actions is the model's score (a stochastic model's latent drawn
    as `per_step_metrics` draws it), and every action set sees the same latent: a model blind to its actions
    moves alike under all of them."""
    from vidpred_ros.data.dataset import ShardDataset
    from vidpred_ros.model import ModelConfig, build_model
    from vidpred_ros.train.evaluate import model_metrics, per_step_metrics

    model = build_model(ModelConfig.for_name(name, "small", image_size=16)).eval()
    data = ShardDataset(tiny_shards, 8, "all", stride=1)
    scores, result = model_metrics(model, data, context=2, batch_size=4, device=torch.device("cpu"))
    alone = per_step_metrics(model, data, context=2, batch_size=4, device=torch.device("cpu"))
    assert scores.psnr == pytest.approx(alone.psnr, abs=1e-4) and scores.ssim == pytest.approx(alone.ssim, abs=1e-5)
    if model.config.stochastic:
        energies = list(result.motion_energy.values())
        assert all(e == pytest.approx(energies[0], rel=1e-5) for e in energies[1:]), result.motion_energy


def test_resume_passes_over_a_corrupt_checkpoint_and_cleans_staging(tmp_path: Path, tiny_shards: Path, capsys) -> None:
    train(config(tmp_path, tiny_shards), progress=False)
    checkpoints = tmp_path / "run" / "checkpoints"
    newest = checkpoints / "step-00000004" / "trainer.safetensors"
    newest.write_bytes(newest.read_bytes()[:100])  # a half-copied file
    (checkpoints / ".step-00000006.abc.partial").mkdir()  # what a killed run left
    resumed = train(config(tmp_path, tiny_shards, iterations=6), resume=True, progress=False)
    assert resumed.steps == 6 and resumed.trained_steps == 4  # from step 2, the last good one
    assert "step-00000004 cannot be restored" in capsys.readouterr().out
    assert not list(checkpoints.glob(".*"))


def test_lazy_shards_read_ahead_train_exactly_like_shards_in_memory(tmp_path: Path, tiny_shards: Path) -> None:
    lazy = train(config(tmp_path / "lazy", tiny_shards, iterations=3, in_memory=False, workers=2), progress=False)
    memory = train(config(tmp_path / "memory", tiny_shards, iterations=3), progress=False)
    a = load_model(Path(lazy.run) / "checkpoints" / "step-00000003" / "model.safetensors").state_dict()
    b = load_model(Path(memory.run) / "checkpoints" / "step-00000003" / "model.safetensors").state_dict()
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=0, atol=0)


def test_fine_tuning_takes_every_layer_but_those_that_read_another_vector_layout(tmp_path: Path) -> None:
    """The shipped model (a 5-D pose layout), given by its name, onto an arm's 6 joint angles: the trunk, heads
    and the image channels of the layer that joins the vectors to the features are taken; the rest of that
    layer and the next-state predictor start fresh."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
    from robot_bags import write_arm_bag

    from vidpred_ros import assets
    from vidpred_ros.data.bags import ConversionOptions
    from vidpred_ros.data.convert import convert_all
    from vidpred_ros.train.loop import initialise_from

    mapping = tmp_path / "joints.yaml"
    mapping.write_text("camera: {topic: /camera/color/image_raw/compressed, type: sensor_msgs/msg/CompressedImage}\n"
                       "state: {source: joints, topic: /joint_states, joints: [joint_1, joint_2, joint_3, joint_4, "
                       "joint_5, joint_6]}\naction: {source: next_state}\n")
    shards = tmp_path / "shards"
    convert_all([write_arm_bag(tmp_path / "arm", seconds=13.0)], shards,
                ConversionOptions(robot=str(mapping), image_size=64, segment="window", window=12), progress=False)
    shipped = load_model(assets.DEFAULT_MODEL)
    run = config(tmp_path, shards, init="cdna_small", iterations=1, val_every=1, checkpoint_every=1)
    report = train(run, progress=False)
    init = report.init
    assert init.layout_changed and init.partly == ("enc3.weight",)
    assert init.fresh == ("state_pred.weight", "state_pred.bias")
    assert init.copied == len(shipped.state_dict()) - 3

    from vidpred_ros.data.dataset import ShardDataset
    from vidpred_ros.model.network import build_model
    from vidpred_ros.train.loop import model_config_for
    model = build_model(model_config_for(run, ShardDataset(shards, 10)))
    before = {k: v.clone() for k, v in model.state_dict().items()}
    initialise_from(model, assets.DEFAULT_MODEL)
    ours, theirs = model.state_dict(), shipped.state_dict()
    assert torch.equal(ours["lstm1.gates.weight"], theirs["lstm1.gates.weight"])
    features = ours["enc3.weight"].shape[0]
    assert torch.equal(ours["enc3.weight"][:, :features], theirs["enc3.weight"][:, :features])
    assert torch.equal(ours["enc3.weight"][:, features:], before["enc3.weight"][:, features:])  # 12 joint channels
    assert torch.equal(ours["state_pred.weight"], before["state_pred.weight"])
    dna = tmp_path / "dna.safetensors"
    from vidpred_ros.model import ModelConfig
    from vidpred_ros.model.checkpoint import save_checkpoint
    save_checkpoint(dna, build_model(ModelConfig.for_name("dna", "small")))
    with pytest.raises(InputError, match=r"init=.*dna.safetensors: a dna/small model at 64 px, this run trains "
                                         r"cdna/small at 64 px"):
        initialise_from(model, dna)


def test_a_stochastic_model_from_a_deterministic_checkpoint_starts_as_it_whatever_the_latent() -> None:
    """All of the checkpoint is taken, the inference network keeps its fresh weights, and the latent's
    inputs to the joining layer start at zero: the model predicts what the checkpoint's does, and one step
    of training opens the inference network's gradient."""
    from vidpred_ros import assets
    from vidpred_ros.model.network import build_model
    from vidpred_ros.train.loop import initialise_from

    shipped = load_model(assets.DEFAULT_MODEL)
    stochastic = build_model(dataclasses.replace(shipped.config, latent_channels=1, latent_global=True,
                                                 posterior_frames=4))
    fresh = {k: v.clone() for k, v in stochastic.state_dict().items()}
    init = initialise_from(stochastic, assets.DEFAULT_MODEL)
    assert not init.partly and init.copied == len(shipped.state_dict()) and not init.layout_changed
    assert set(init.fresh) == {n for n in stochastic.state_dict() if n.startswith(("posterior.", "latent_in."))}
    ours, theirs = stochastic.state_dict(), shipped.state_dict()
    assert not ours["latent_in.weight"].any()
    assert all(torch.equal(ours[n], fresh[n]) for n in ours if n.startswith("posterior."))
    assert all(torch.equal(ours[n], theirs[n]) for n in theirs)

    g = torch.Generator().manual_seed(0)
    size = shipped.config.image_size
    frames = torch.rand(2, 4, 3, size, size, generator=g)
    states, actions = torch.randn(2, 4, 5, generator=g), torch.randn(2, 3, 5, generator=g)
    stochastic.train()
    with torch.no_grad():
        expected = shipped(frames, states, actions).frames
        for latent in (torch.full((2, 1, 1, 1), -3.0), torch.full((2, 1, 1, 1), 3.0)):
            torch.testing.assert_close(stochastic(frames, states, actions, latent=latent).frames, expected)
    optimizer = torch.optim.SGD(stochastic.parameters(), lr=0.1)
    for step in range(2):
        optimizer.zero_grad()
        out = stochastic(frames, states, actions, latent="posterior_mean")
        (out.frames - frames[:, 1:]).square().mean().backward()
        gradient = sum(p.grad.abs().sum().item() for p in stochastic.posterior.parameters() if p.grad is not None)
        assert (gradient == 0) == (step == 0)
        optimizer.step()


def test_latent_heads_from_a_stochastic_checkpoint_without_them_start_as_it() -> None:
    """The shipped stochastic model's weights all carry over; the heads' latent weights start at zero, so
    the model predicts what the checkpoint's does under every latent."""
    from vidpred_ros import assets
    from vidpred_ros.model.network import build_model
    from vidpred_ros.train.loop import initialise_from

    shipped = load_model(assets.STOCHASTIC_MODEL)
    heads = build_model(dataclasses.replace(shipped.config, latent_heads=True)).eval()
    init = initialise_from(heads, assets.STOCHASTIC_MODEL)
    assert set(init.fresh) == {"latent_transforms.weight", "latent_pixels.weight", "latent_masks.weight"}
    assert init.copied == len(shipped.state_dict()) and not init.partly
    g = torch.Generator().manual_seed(0)
    size, channels = shipped.config.image_size, shipped.config.latent_channels
    frames = torch.rand(2, 4, 3, size, size, generator=g)
    states, actions = torch.randn(2, 4, 5, generator=g), torch.randn(2, 3, 5, generator=g)
    with torch.no_grad():
        for latent in (torch.full((2, channels, 1, 1), -2.0), torch.randn(2, channels, 1, 1, generator=g)):
            torch.testing.assert_close(heads(frames, states, actions, latent=latent).frames,
                                       shipped(frames, states, actions, latent=latent).frames)


def test_fine_tuning_on_the_models_own_layout_keeps_its_normalisation_and_validates_first(tmp_path: Path) -> None:
    """The shipped model's weights were learned on its input scales: a fine-tuning run on the same vector layout
    keeps them rather than the new pushes' statistics, and its curve starts with the untrained weights."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from vidpred_ros import assets
    from vidpred_ros.data.bags import ConversionOptions
    from vidpred_ros.data.convert import convert_all
    from vidpred_ros.data.dataset import ShardDataset

    shards = tmp_path / "shards"
    convert_all([assets.sample_bag("seen")], shards, ConversionOptions(), progress=False)
    run = config(tmp_path, shards, init=str(assets.DEFAULT_MODEL), iterations=2, image_every=100)
    train(run, progress=False)
    trained = load_model(tmp_path / "run" / "checkpoints" / "step-00000002" / "model.safetensors").config
    shipped = load_model(assets.DEFAULT_MODEL).config
    fields = ("state_mean", "state_std", "action_mean", "action_std")
    assert [getattr(trained, f) for f in fields] == [getattr(shipped, f) for f in fields]
    assert ShardDataset(shards, 10).stats.state_mean != shipped.state_mean  # the data's own would differ
    steps = [e.step for e in EventAccumulator(str(tmp_path / "run" / "tensorboard")).Reload().Scalars("val/loss")]
    assert steps == [0, 2]
