"""The training loop: one function, read top to bottom (after nanoGPT's train.py).

Data order, scheduled-sampling draws and everything else random are pure
functions of (seed, step), so ``--resume`` from a checkpoint continues exactly
where the killed run would have gone. Checkpoints are folders written
atomically (model.safetensors, which alone rebuilds the model, and
trainer.safetensors with the optimiser state and step); ``last`` names the
newest. Runs under ``torchrun`` use DistributedDataParallel, each rank taking
its slice of every global batch.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import time
from collections import deque
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from vidpred_ros import typed_json
from vidpred_ros.assets import model_path
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.errors import InputError
from vidpred_ros.fileio import atomic_directory, atomic_write_text, remove_staging
from vidpred_ros.model.checkpoint import load_model, read_metadata, save_checkpoint
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.device import autocast, precision_on, resolve_device
from vidpred_ros.model.network import (
    LATENT_HEADS,
    Predictor,
    build_model,
    kl_to_prior,
    scheduled_sampling_count,
)
from vidpred_ros.robot.vectors import normalisation_scale
from vidpred_ros.train.config import TrainConfig
from vidpred_ros.train.metrics import psnr, ssim
from vidpred_ros.train.run_folder import MODEL_FILE, TRAINER_FILE, RunFolder


@dataclass(frozen=True)
class Validation:
    """Free-running validation: loss, and PSNR/SSIM per predicted step."""

    loss: float
    psnr: tuple[float, ...]
    ssim: tuple[float, ...]
    sequences: int


@dataclass(frozen=True)
class TrainReport:
    run: str
    model: str
    preset: str
    steps: int
    trained_steps: int
    seconds: float
    device: str
    world_size: int
    samples_per_s: float          # over the iterations proper, without validation, pictures and checkpoints
    last_val: Validation | None
    init: Initialisation | None = None   # where a fine-tuning run's weights came from


@dataclass(frozen=True)
class Initialisation:
    """A run started from another model's weights (``init=CKPT``): what was taken, and what starts fresh."""

    checkpoint: str
    copied: int                   # parameter tensors taken whole
    partly: tuple[str, ...]       # taken in part: the image channels of the layer that also reads the vectors
    fresh: tuple[str, ...]        # initialised anew: the layers that read another vector layout
    layout_changed: bool


class TrainingError(RuntimeError):
    """Training cannot go on (the loss diverged); the message says which checkpoint is good."""



def batch_indices(step: int, batch_size: int, count: int, seed: int) -> np.ndarray:
    """The global batch of a step: consecutive slots of a stream of per-epoch permutations."""
    slots = np.arange(step * batch_size, (step + 1) * batch_size)
    epochs, positions = np.divmod(slots, count)
    out = np.empty(batch_size, dtype=np.int64)
    for epoch in np.unique(epochs):
        permutation = np.random.default_rng([seed, int(epoch)]).permutation(count)
        out[epochs == epoch] = permutation[positions[epochs == epoch]]
    return out


def sequence_loss(model_out, frames: torch.Tensor, states: torch.Tensor, context: int,
                  state_weight: float, kl_weight: float = 0.0
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Mean over the predicted frames of pixel MSE, plus state_weight times the state MSE (the original),
    plus kl_weight times the batch's mean KL of the posterior to the prior where the model inferred one
    (SV2P). Returns (loss, image MSE, state MSE, KL)."""
    image = (model_out.frames[:, context - 1:].float() - frames[:, context:]).square().mean()
    state = (model_out.states[:, context - 1:].float() - states[:, context:]).square().mean()
    kl = image.new_zeros(())
    if getattr(model_out, "latent_mean", None) is not None:
        kl = kl_to_prior(model_out.latent_mean.float(), model_out.latent_logvar.float()).mean()
    return image + state_weight * state + kl_weight * kl, image, state, kl


def model_config_for(config: TrainConfig, dataset: ShardDataset) -> ModelConfig:
    """The model a run trains, with the data's image size, vector sizes and normalisation."""
    meta, stats = dataset.manifest.meta, dataset.stats
    latent = {"latent_channels": config.latent_channels} if config.latent_channels else {}
    return ModelConfig.for_name(config.model, config.preset, **latent, image_size=meta.image_size,
                                posterior_frames=config.sequence_length, latent_min_logvar=config.latent_min_logvar,
                                state_dim=meta.state_dim, action_dim=meta.action_dim,
                                context_frames=config.context_frames, frame_rate_hz=meta.frame_rate_hz,
                                state_mean=stats.state_mean,
                                state_std=normalisation_scale(stats.state_std, meta.state_fields),
                                action_mean=stats.action_mean,
                                action_std=normalisation_scale(stats.action_std, meta.action_fields),
                                state_names=tuple(f.name for f in meta.state_fields),
                                action_names=tuple(f.name for f in meta.action_fields))


def _layout(config: ModelConfig) -> tuple:
    return config.state_names, config.action_names, config.state_dim, config.action_dim


def keep_normalisation(ours: ModelConfig, checkpoint: str | Path) -> ModelConfig:
    """Fine-tuning on the checkpoint's vector layout keeps its normalisation: its weights were learned on those
    input scales, and the statistics of a few new pushes would move every input (on 8 collected pushes the
    untrained model's validation loss was 9 % higher with theirs). Another layout trains its vector layers
    afresh, on the data's own."""
    theirs = load_model(checkpoint).config
    if _layout(ours) != _layout(theirs):
        return ours
    return dataclasses.replace(ours, state_mean=theirs.state_mean, state_std=theirs.state_std,
                               action_mean=theirs.action_mean, action_std=theirs.action_std)


#: A stochastic model's parameters that a deterministic one lacks: the inference network and the latent's
#: weights into the trunk, and into the heads where it has them.
LATENT_HEAD_PATH = tuple(f"{name}." for name in LATENT_HEADS)
LATENT_PATH = ("posterior.", "latent_in.", *LATENT_HEAD_PATH)

#: The parameters that read the state and action vectors: the layer joining them to the image features
#: (its first ``image_channels`` inputs are the features) and the next-state predictor.
VECTOR_LAYERS = ("enc3.weight", "state_pred.weight", "state_pred.bias")


def initialise_from(model: Predictor, checkpoint: str | Path) -> Initialisation:
    """Copy a trained model's weights into ``model`` (fine-tuning). Where the vector layouts differ (other
    state or action names or sizes), the layers that read the vectors start fresh, but for the image
    channels of the one that joins them to the features; every other tensor must match, else InputError.

    A stochastic model from a deterministic checkpoint takes all of it, keeps its own fresh inference
    network, and starts the latent's weights into the joining layer (``latent_in``) at zero, so it begins
    as the checkpoint's model whatever the latent. Random weights there would make the latent noise the
    decoder pays for, and the inference network would learn to send one constant; from zero they grow by
    how the latent tracks the error, and the inference network's gradient follows them from the first
    step on (as LoRA's zero half does: Hu et al. 2021, https://arxiv.org/abs/2106.09685). One with
    ``latent_heads`` from a stochastic checkpoint without them takes all of it, its heads' latent weights
    at zero as they are built: it too begins as the checkpoint's model."""
    source = load_model(checkpoint)
    ours, theirs = model.config, source.config
    layout_changed = _layout(ours) != _layout(theirs)
    weights, copied, partly, fresh = source.state_dict(), 0, [], []
    mismatched = []
    adds_latent = ours.stochastic and not theirs.stochastic
    adds_heads = ours.latent_heads and not theirs.latent_heads
    with torch.no_grad():
        for name, tensor in model.state_dict().items():
            given = weights.get(name)
            if adds_latent and name.startswith(LATENT_PATH):
                if name.startswith("latent_in."):
                    tensor.zero_()
                fresh.append(name)
            elif adds_heads and name.startswith(LATENT_HEAD_PATH):
                fresh.append(name)  # zero, as built
            elif name in VECTOR_LAYERS and layout_changed:
                if name == "enc3.weight" and given is not None and given.shape[0] == tensor.shape[0]:
                    tensor[:, :tensor.shape[0]] = given[:, :tensor.shape[0]]  # the image features' channels
                    partly.append(name)
                else:
                    fresh.append(name)
            elif given is not None and given.shape == tensor.shape:
                tensor.copy_(given)
                copied += 1
            else:
                mismatched.append(f"{name} {tuple(tensor.shape)} vs {None if given is None else tuple(given.shape)}")
    if mismatched:
        raise InputError(f"init={checkpoint}: a {theirs.name}/{theirs.preset} model at {theirs.image_size} px, "
                         f"this run trains {ours.name}/{ours.preset} at {ours.image_size} px: "
                         f"{', '.join(mismatched[:3])}" + (" ..." if len(mismatched) > 3 else ""))
    return Initialisation(str(checkpoint), copied, tuple(partly), tuple(fresh), layout_changed)


def _get_batch(dataset: ShardDataset, indices: np.ndarray, device: torch.device) -> dict[str, torch.Tensor]:
    batch = dataset.batch(torch.from_numpy(indices))
    if device.type == "cuda" and not dataset.in_memory:
        batch = {key: value.pin_memory() for key, value in batch.items()}  # so the copy below is asynchronous
    return {key: value.to(device, non_blocking=True) for key, value in batch.items()}


def batches(dataset: ShardDataset, config: TrainConfig, first_step: int, device: torch.device, rank: int = 0,
            world: int = 1) -> Iterator[dict[str, torch.Tensor]]:
    """The batches of steps first_step, first_step + 1, ...: read one step ahead by ``config.workers``
    threads while the model trains on the current one (shards on disk: NumPy's reads and copies release
    the GIL), or gathered on the device when the data is in memory. The order is the steps' own."""
    def fetch(step: int) -> dict[str, torch.Tensor]:
        return _get_batch(dataset, batch_indices(step, config.batch_size, len(dataset), config.seed)[rank::world],
                          device)

    if dataset.in_memory or config.workers == 0:
        yield from map(fetch, itertools.count(first_step))
        return
    with ThreadPoolExecutor(config.workers) as pool:
        ahead = deque(pool.submit(fetch, first_step + i) for i in range(config.workers))
        for step in itertools.count(first_step + config.workers):
            batch = ahead.popleft().result()
            ahead.append(pool.submit(fetch, step))
            yield batch


@torch.no_grad()
def validate(model: Predictor, dataset: ShardDataset, config: TrainConfig, device: torch.device,
             mixed) -> Validation:
    """Loss and per-step PSNR/SSIM on the validation split, scheduled sampling off."""
    model.eval()
    count = min(len(dataset), config.val_batches * config.batch_size)
    losses, psnrs, ssims = [], [], []
    for start in range(0, count, config.batch_size):
        batch = _get_batch(dataset, np.arange(start, min(count, start + config.batch_size)), device)
        with mixed:  # a stochastic model's latent from the prior, as at test time, the same draws every time
            out = model(batch["frames"], batch["states"], batch["actions"],
                        generator=torch.Generator().manual_seed(config.seed + start))
        loss = sequence_loss(out, batch["frames"], batch["states"], config.context_frames,
                             config.state_loss_weight)[0]
        predicted, truth = out.frames[:, config.context_frames - 1:].float(), batch["frames"][:, config.context_frames:]
        losses.append(loss.item() * len(truth))
        psnrs.append(psnr(predicted.clamp(0, 1), truth))
        ssims.append(ssim(predicted.clamp(0, 1), truth))
    model.train()
    return Validation(sum(losses) / count, tuple(torch.cat(psnrs).mean(0).tolist()),
                      tuple(torch.cat(ssims).mean(0).tolist()), count)


def save_training_checkpoint(run: RunFolder, model: Predictor, optimizer: torch.optim.Optimizer, step: int,
                             extra: dict[str, Any]) -> Path:
    """Write the step's checkpoint folder atomically and make it the latest."""
    folder = run.step_folder(step)
    state = optimizer.state_dict()
    tensors = {f"state.{i}.{k}": v.detach().cpu().contiguous() for i, s in state["state"].items()
               for k, v in s.items()}
    meta = {"step": str(step), "param_groups": json.dumps(state["param_groups"]), "extra": json.dumps(extra)}

    def fill(tmp: Path) -> None:
        save_checkpoint(tmp / MODEL_FILE, model, extra={"step": str(step)})
        save_file(tensors, str(tmp / TRAINER_FILE), metadata=meta)

    atomic_directory(folder, fill)
    run.mark_latest(folder)
    return folder


def load_training_checkpoint(run: RunFolder, model: Predictor, optimizer: torch.optim.Optimizer,
                             warn=print) -> tuple[int, Validation | None]:
    """Restore the newest readable checkpoint into model and optimizer; its step and last validation.

    A checkpoint that cannot be read (a corrupt file, a half-copied folder) is passed over, saying
    so, for the previous one: the trainer keeps two.
    """
    folders = run.candidates()
    if not folders:
        raise InputError(f"--resume: {run.root} has no checkpoint to resume from")
    for folder in folders:
        try:
            return _restore(folder, model, optimizer)
        except (InputError, KeyError, ValueError, RuntimeError, OSError) as error:
            warn(f"--resume: {folder} cannot be restored ({type(error).__name__}: {error}); trying an older one")
    raise InputError(f"--resume: no checkpoint of {run.root} can be restored (tried {[f.name for f in folders]})")


def _restore(folder: Path, model: Predictor, optimizer: torch.optim.Optimizer) -> tuple[int, Validation | None]:
    saved = load_model(folder / MODEL_FILE)
    if saved.config != model.config:
        raise InputError(f"--resume: {folder} holds model {saved.config.name} with another config than this run")
    model.load_state_dict(saved.state_dict())
    meta = read_metadata(folder / TRAINER_FILE)
    tensors = load_file(str(folder / TRAINER_FILE))
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        _, index, name = key.split(".", 2)
        state.setdefault(int(index), {})[name] = value

    def header(key: str) -> Any:
        return typed_json.parse(meta[key], f"{folder / TRAINER_FILE}: {key}", 2**20, 8)

    optimizer.load_state_dict({"state": state, "param_groups": header("param_groups")})
    last_val = header("extra").get("last_val")
    return int(meta["step"]), typed_json.load(Validation, last_val, f"{folder}: last_val") if last_val else None


@dataclass(frozen=True)
class _Process:
    """This process's place in a ``torchrun`` group (one process without it) and its device."""

    world: int
    rank: int
    device: torch.device


def train(config: TrainConfig, resume: bool = False, progress: bool = True) -> TrainReport:
    """Train (or resume) a run; returns a summary with throughput and the last validation."""
    process = _join(config)
    device, rank, world = process.device, process.rank, process.world
    run = RunFolder(config.out)
    if not resume and run.latest() is not None:
        raise InputError(f"run folder {run.root} already holds checkpoints: pass --resume or choose another --out")
    train_set, val_set = _datasets(config, device if config.in_memory else torch.device("cpu"))
    model, optimizer, step, last_val, init = _start(config, train_set, run, resume, device)
    if rank == 0:  # only once the data and the checkpoint are known to train on: a failed start leaves no run
        # folder behind, and a refused --resume the run's settings as they were
        run.root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(run.config, json.dumps(config.to_dict(), indent=1, sort_keys=True) + "\n")
    if rank == 0 and run.checkpoints.is_dir():
        remove_staging(run.checkpoints)  # what a killed run left
    # A stochastic model's inference network sits out phase 1, and DDP has to expect it.
    trained = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=model.config.stochastic) \
        if world > 1 else model
    precision = precision_on(device, "bf16" if config.bf16 else "fp32")
    model.lay_out_for(precision)  # channels last trains fp32 faster on a CPU, NCHW bf16
    mixed = autocast(device, precision)
    writer = None
    if rank == 0:
        from torch.utils.tensorboard import SummaryWriter
        writer = SummaryWriter(str(run.tensorboard), purge_step=step)

    local_batch = config.batch_size // world
    bar = tqdm(total=config.iterations, initial=step, unit="it", disable=not progress or rank != 0,
               desc=f"train {model.config.name}/{model.config.preset}")
    start_time, start_step = time.perf_counter(), step
    iterating = 0.0  # seconds in iterations proper (batches, steps), not validation, pictures or checkpoints
    if writer is not None and init is not None and step == 0:
        # A fine-tuning run's curve starts from the weights it was given, so it shows what training changed.
        last_val = validate(model, val_set, config, device, mixed)
        _log_validation(writer, 0, last_val)
    model.train()
    stream = batches(train_set, config, step, device, rank, world)
    while step < config.iterations:
        began = time.perf_counter()
        batch = next(stream)
        ground_truth = scheduled_sampling_count(step, local_batch, config.schedule_k)
        generator = torch.Generator().manual_seed(config.seed * 1_000_003 + step * world + rank)
        latent, kl_weight = config.latent_phase(step)
        with mixed:
            out = trained(batch["frames"], batch["states"], batch["actions"], num_ground_truth=ground_truth,
                          generator=generator, latent=latent)
        loss, image_loss, state_loss, kl = sequence_loss(out, batch["frames"], batch["states"],
                                                         config.context_frames, config.state_loss_weight, kl_weight)
        if not torch.isfinite(loss):
            raise TrainingError(f"loss became {loss.item()} at step {step}; stopped without saving. "
                                f"Last good checkpoint: {run.latest() or 'none'}")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        step += 1
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        iterating += time.perf_counter() - began
        bar.update(1)
        if writer is None:
            continue
        if step % config.log_every == 0 or step == config.iterations:
            rate = (step - start_step) * config.batch_size / max(iterating, 1e-9)
            bar.set_postfix(loss=f"{loss.item():.5f}", samples_s=f"{rate:.1f}", gt=ground_truth)
            _log_training(writer, step, (loss, image_loss, state_loss), ground_truth,
                          optimizer.param_groups[0]["lr"], rate)
            if model.config.stochastic:
                writer.add_scalar("train/kl", kl.item(), step)
                writer.add_scalar("train/kl_weight", kl_weight, step)
        if step % config.val_every == 0 or step == config.iterations:
            last_val = validate(model, val_set, config, device, mixed)
            _log_validation(writer, step, last_val)
        if step % config.image_every == 0 or step == config.iterations:
            _log_images(writer, model, val_set, config, device, mixed, step)
        if step % config.checkpoint_every == 0 or step == config.iterations:
            save_training_checkpoint(run, model, optimizer, step, {"last_val": typed_json.dump(last_val)})
            writer.flush()
    bar.close()
    seconds = time.perf_counter() - start_time
    if writer is not None:
        writer.close()
    if world > 1:
        dist.barrier()
    return TrainReport(str(run.root), model.config.name, model.config.preset, step, step - start_step, seconds,
                       str(device), world, (step - start_step) * config.batch_size / iterating if iterating else 0.0,
                       last_val, init)


def _start(config: TrainConfig, train_set: ShardDataset, run: RunFolder, resume: bool, device: torch.device
           ) -> tuple[Predictor, torch.optim.Optimizer, int, Validation | None, Initialisation | None]:
    """The model and optimiser at the run's first step: fresh, from ``init`` weights (fine-tuning), or as
    the run's newest checkpoint left them (resumed); the step and the last validation."""
    torch.manual_seed(config.seed)
    model_config = model_config_for(config, train_set)
    init_path = model_path(config.init) if config.init else None
    if init_path:  # also when resumed, so the run keeps the normalisation it started with
        model_config = keep_normalisation(model_config, init_path)
    model = build_model(model_config).to(device)
    if not any(True for _ in model.parameters()):
        raise InputError(f"model {config.model!r} has no parameters to train")
    init = initialise_from(model, init_path) if init_path and not (resume and run.latest()) else None
    optimizer = torch.optim.Adam(parameter_groups(model, config), lr=config.lr)
    step, last_val = (load_training_checkpoint(run, model, optimizer) if resume else (0, None))
    return model, optimizer, step, last_val, init


def parameter_groups(model: Predictor, config: TrainConfig) -> list[dict]:
    """Adam's groups: a stochastic model's latent path (the inference network and the latent's weights into
    the trunk and heads) at ``latent_lr_scale`` times the rest's learning rate: beside a trunk fine-tuned from a
    trained model it is the one part that starts from nothing (docs/paper.md)."""
    named = list(model.named_parameters())
    latent = [p for name, p in named if name.startswith(LATENT_PATH)]
    if not latent:
        return [{"params": [p for _, p in named]}]
    return [{"params": [p for name, p in named if not name.startswith(LATENT_PATH)]},
            {"params": latent, "lr": config.lr * config.latent_lr_scale}]


def _join(config: TrainConfig) -> _Process:
    """This process's device, and its process group where ``torchrun`` started several."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = resolve_device(config.device, int(os.environ.get("LOCAL_RANK", "0")))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if config.threads:
        torch.set_num_threads(config.threads)
    if config.batch_size % world:
        raise InputError(f"batch_size={config.batch_size} must divide evenly over {world} processes")
    return _Process(world, rank, device)


def _datasets(config: TrainConfig, device: torch.device) -> tuple[ShardDataset, ShardDataset]:
    """The training and validation windows of the shards, both needed."""
    if not config.data:
        raise InputError("no training data: set data=DIR (a shard folder) or pass --data")
    train_set = ShardDataset(config.data, config.sequence_length, "train", config.val_fraction, config.seed,
                             in_memory=config.in_memory, device=device)
    val_set = ShardDataset(config.data, config.sequence_length, "val", config.val_fraction, config.seed,
                           in_memory=config.in_memory, device=device, check=False)
    if len(train_set) == 0 or len(val_set) == 0:
        raise InputError(f"{config.data}: {len(train_set)} training and {len(val_set)} validation windows of "
                         f"{config.sequence_length} frames; need both (at least two episodes of "
                         f"sequence_length={config.sequence_length} frames or more)")
    return train_set, val_set


def _log_training(writer, step: int, losses: tuple[torch.Tensor, ...], ground_truth: int, lr: float,
                  samples_per_s: float) -> None:
    loss, image_loss, state_loss = (value.item() for value in losses)
    for name, value in (("loss", loss), ("image_mse", image_loss), ("state_mse", state_loss),
                        ("ground_truth_inputs", ground_truth), ("lr", lr), ("samples_per_s", samples_per_s)):
        writer.add_scalar(f"train/{name}", value, step)


def _log_validation(writer, step: int, validation: Validation) -> None:
    writer.add_scalar("val/loss", validation.loss, step)
    for t, (p, s) in enumerate(zip(validation.psnr, validation.ssim, strict=True)):
        writer.add_scalar(f"val_psnr/step_{t + 1:02d}", p, step)
        writer.add_scalar(f"val_ssim/step_{t + 1:02d}", s, step)
    writer.add_scalar("val/psnr_mean", float(np.mean(validation.psnr)), step)


@torch.no_grad()
def _log_images(writer, model: Predictor, dataset: ShardDataset, config: TrainConfig, device, mixed,
                step: int) -> None:
    """Ground truth over prediction for the first validation sequence, one image per time step."""
    batch = _get_batch(dataset, np.arange(1), device)
    model.eval()
    with mixed:
        out = model(batch["frames"], batch["states"], batch["actions"], generator=torch.Generator().manual_seed(0))
    model.train()
    context_frames = config.context_frames
    truth, predicted = batch["frames"][0, context_frames:], out.frames[0, context_frames - 1:].float().clamp(0, 1)
    writer.add_images("val/ground_truth_over_prediction", torch.cat([truth, predicted], dim=2), step)
