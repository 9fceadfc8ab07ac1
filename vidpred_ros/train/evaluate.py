"""`vidpred eval`: per-step PSNR and SSIM of a model and the copy-last-frame baseline.

Protocol (docs/metrics.md): the first window of context + horizon frames of
every test episode, predicted free-running from the recorded actions; metrics
per frame, averaged over sequences, reported per predicted step; episodes are
grouped by their ``objects`` (seen / novel) when the data says so.

With ``samples`` S, each window is imagined S times (a stochastic model's latent
drawn from the prior each time) and best-, mean- and worst-of-S PSNR/SSIM are
reported per step, with how well the samples' spread matches their error; a
``reference`` checkpoint (e.g. the deterministic model trained alike) is scored
on the same windows beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from vidpred_ros.assets import model_path
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.data.shards import load_manifest
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import Predictor, build_model
from vidpred_ros.options import check, option
from vidpred_ros.robot.vectors import counterfactual, counterfactual_origin
from vidpred_ros.train.metrics import (
    QUOTED_STEP,
    best_mean_worst,
    motion_energy,
    nyquist_share,
    psnr,
    spearman,
    ssim,
    truth_rank,
)

ONE_WINDOW_PER_EPISODE = 10**9  # a stride longer than any episode
#: The paper's counterfactual action sets: recorded, none, and more of the same motion.
ACTION_SETS = ("recorded", "zero", "scale:1.5")
#: A pixel is static where no channel of the ground truth moved more than this from the last context
#: frame, changing where one moved more than ``CHANGING``.
STATIC, CHANGING = 0.02, 0.1
#: A transform copies in place where at least this much of its weight stays on the pixel itself.
IDENTITY = 0.8


@dataclass(frozen=True)
class StepMetrics:
    """Means over sequences, one value per predicted step."""

    psnr: tuple[float, ...]
    ssim: tuple[float, ...]


@dataclass(frozen=True)
class Fidelity:
    """How a model uses its actions and masks, per predicted step (docs/metrics.md)."""

    motion_energy: dict[str, tuple[float, ...]]    # action set -> mean |prediction - last context frame|
    action_psnr: dict[str, tuple[float, ...]]      # action set -> PSNR against the recorded future
    # Pooled over every predicted step's static (or changing) pixels; None without masks or such pixels.
    background_static: float | None                # mean background mask on static pixels
    background_changing: float | None              # ... on changing pixels
    copy_static: float | None                      # background + near-identity transforms, on static pixels
    mask_nyquist: float | None                     # share of the masks' non-DC energy at the Nyquist row/column


@dataclass(frozen=True)
class SampleMetrics:
    """S imagined futures per window against the recorded one (docs/metrics.md)."""

    samples: int
    psnr: dict[str, tuple[float, ...]]   # "best", "mean", "worst" of S -> per step
    ssim: dict[str, tuple[float, ...]]
    #: Per step: RMS distance of the samples from their mean, and of their mean from the truth. Samples
    #: as spread as the outcome give spread ~ error.
    spread: tuple[float, ...]
    error: tuple[float, ...]
    #: Over the windows, at QUOTED_STEP (or the last step): Spearman's correlation of spread and error
    #: (above 0: the samples differ where the prediction is uncertain), and the histogram in ten bins of
    #: the true motion energy's rank among the samples' (flat where they are calibrated) with the share
    #: of windows whose truth lies beyond every sample (calibrated: 2 / (S + 1)).
    spread_error_correlation: float
    rank_histogram: tuple[int, ...]
    truth_outside: float
    #: Per step, PSNR with the latent the inference network reads from the recorded future (its mean), and
    #: with the one it reads from the window before's future (the first window takes the last's): a latent
    #: that carries this window's outcome scores above the other's; one the same for every window scores
    #: alike. None for a deterministic model, or where the windows are not the inference network's length
    #: (posterior_frames) or are fewer than two.
    posterior_psnr: tuple[float, ...] | None = None
    other_posterior_psnr: tuple[float, ...] | None = None


@dataclass(frozen=True)
class GroupResult:
    data: str
    sequences: int
    model: StepMetrics
    copy: StepMetrics
    fidelity: Fidelity | None = None
    samples: SampleMetrics | None = None
    reference: StepMetrics | None = None


@dataclass(frozen=True)
class EvalReport:
    checkpoint: str
    model: str
    preset: str
    horizon: int
    groups: dict[str, GroupResult]    # by object set ("seen", "novel", or "all")
    plot: str | None = None
    reference: str | None = None      # the checkpoint scored beside it
    reference_model: str | None = None


def object_groups(root: Path) -> list[str]:
    return sorted({episode.object_set or "all" for episode in load_manifest(root).episodes})


@torch.no_grad()
def batches(dataset: ShardDataset, batch_size: int, progress: str | None = None):
    """The dataset's windows in order, a batch at a time; ``progress`` labels a progress bar on stderr."""
    starts = range(0, len(dataset), batch_size)
    for start in tqdm(starts, desc=progress, unit="batch", leave=False, disable=progress is None):
        yield dataset.batch(np.arange(start, min(len(dataset), start + batch_size)))


def per_step_metrics(model: Predictor, dataset: ShardDataset, context: int, batch_size: int,
                     device: torch.device, progress: str | None = None) -> StepMetrics:
    psnrs, ssims = [], []
    generator = torch.Generator().manual_seed(0)  # a stochastic model's one draw per window, the same every run
    for batch in batches(dataset, batch_size, progress):
        frames, states, actions = (batch[k].to(device) for k in ("frames", "states", "actions"))
        predicted = model(frames, states, actions, generator=generator).finite().frames[:, context - 1:]
        predicted = predicted.float().clamp(0, 1)
        psnrs.append(psnr(predicted, frames[:, context:]).cpu())
        ssims.append(ssim(predicted, frames[:, context:]).cpu())
    return StepMetrics(tuple(torch.cat(psnrs).mean(0).tolist()), tuple(torch.cat(ssims).mean(0).tolist()))


#: Windows per pass of the inference network over the test set (it runs once per window, ahead of the samples).
POSTERIOR_BATCH = 32


@torch.no_grad()
def sample_metrics(model: Predictor, dataset: ShardDataset, context: int, samples: int, device: torch.device,
                   progress: str | None = None) -> SampleMetrics:
    """Each window imagined ``samples`` times from its context and recorded actions (one shared context,
    ``Predictor.rollout``), scored against the recorded future."""
    generator = torch.Generator().manual_seed(0)
    psnrs, ssims, spreads, errors, sample_energy, true_energy, posterior = [], [], [], [], [], [], []
    infers = model.config.stochastic and len(dataset) > 1 and dataset.sequence_length == model.config.posterior_frames
    inferred_means = torch.cat([model.posterior(batch["frames"].to(device))[0]
                                for batch in batches(dataset, POSTERIOR_BATCH)]) if infers else None
    for index in tqdm(range(len(dataset)), desc=progress, unit="window", leave=False, disable=progress is None):
        window = dataset.batch(np.array([index]))
        frames, states, actions = (window[k][0].to(device) for k in ("frames", "states", "actions"))
        out = model.rollout(frames[:context], states[:context], actions[:context - 1], actions[None, context - 1:],
                            return_masks=False, return_transforms=False, samples=samples, generator=generator)
        predicted = out.finite().frames.float().clamp(0, 1)   # (S, T, C, H, W)
        truth = frames[context:]
        psnrs.append(psnr(predicted, truth[None]).cpu())
        ssims.append(ssim(predicted, truth[None].expand_as(predicted)).cpu())
        mean = predicted.mean(dim=0)
        spreads.append((predicted - mean).square().mean(dim=(0, 2, 3, 4)).sqrt().cpu())
        errors.append((mean - truth).square().mean(dim=(1, 2, 3)).sqrt().cpu())
        last = frames[context - 1:context][None]
        sample_energy.append(motion_energy(last, predicted).cpu())
        true_energy.append(motion_energy(last, truth[None])[0].cpu())
        if infers:
            latents = inferred_means[[index, index - 1]]   # own, the window before's
            repeated = [x[None].expand(2, *x.shape) for x in (frames, states, actions)]
            inferred = model(*repeated, latent=latents).finite().frames
            posterior.append(psnr(inferred[:, context - 1:].float().clamp(0, 1), truth[None]).cpu())
    at = min(QUOTED_STEP, predicted.shape[1]) - 1
    ranks = truth_rank(torch.stack(sample_energy)[:, :, at], torch.stack(true_energy)[:, at], generator)
    spread, error = torch.stack(spreads), torch.stack(errors)
    return SampleMetrics(
        samples if model.config.stochastic else 1,
        {k: tuple(v.mean(0).tolist()) for k, v in best_mean_worst(torch.stack(psnrs)).items()},
        {k: tuple(v.mean(0).tolist()) for k, v in best_mean_worst(torch.stack(ssims)).items()},
        tuple(spread.square().mean(0).sqrt().tolist()), tuple(error.square().mean(0).sqrt().tolist()),
        spearman(spread[:, at], error[:, at]) if len(spread) > 1 else float("nan"),
        tuple(torch.histc((ranks.double() + 0.5) / (out.samples + 1), bins=10, min=0, max=1).long().tolist()),
        float(((ranks == 0) | (ranks == out.samples)).double().mean()),
        *((tuple(v.tolist()) for v in torch.stack(posterior).mean(0)) if posterior else (None, None)))


def _identity_weight(model: Predictor, masks: torch.Tensor, transforms: torch.Tensor) -> torch.Tensor:
    """(B, T, H, W) the mask weight of transforms that keep at least IDENTITY of a pixel in place."""
    config = model.config
    first = 1 + model.generated_channels      # the first transformed image's mask
    transformed = masks[:, :, first:]
    if config.kind == "dna":                  # (B, T, k*k, H, W): the centre of each pixel's kernel
        centre = transforms[:, :, transforms.shape[2] // 2]
        return transformed[:, :, 0] * (centre >= IDENTITY)
    if config.kind == "cdna":                 # (B, T, K, k, k)
        kernel = config.kernel_size
        flags = transforms[:, :, :, kernel // 2, kernel // 2] >= IDENTITY
    else:                                     # stp (B, T, K, 2, 3): within a tenth of a pixel of the identity
        identity = torch.tensor([[1.0, 0, 0], [0, 1.0, 0]], device=transforms.device)
        flags = (transforms - identity).abs().amax(dim=(-2, -1)) < 0.2 / config.image_size
    flags = flags[:, :, :transformed.shape[2]].to(masks.dtype)
    return (transformed * flags[..., None, None]).sum(dim=2)


@torch.no_grad()
def model_metrics(model: Predictor, dataset: ShardDataset, context: int, batch_size: int,
                  device: torch.device, progress: str | None = None) -> tuple[StepMetrics, Fidelity]:
    """Per-step PSNR/SSIM under the recorded actions, and the counterfactual motion and PSNR and where the
    masks copy, over the dataset's windows: one pass per action set, the recorded one scored for both. A
    stochastic model draws one latent per window, the same under every action set (and every run), so the
    action sets differ by their actions alone."""
    generator = torch.Generator().manual_seed(0)
    energy = {kind: [] for kind in ACTION_SETS}
    action_psnr = {kind: [] for kind in ACTION_SETS}
    recorded_ssim, static, changing, copy, nyquist = [], [], [], [], []
    for batch in batches(dataset, batch_size, progress):
        frames, states, actions = (batch[k].to(device) for k in ("frames", "states", "actions"))
        last = frames[:, context - 1:context]
        origin = counterfactual_origin(states.cpu().numpy(), actions.cpu().numpy(), context)
        draws = generator.get_state()
        for kind in ACTION_SETS:
            varied = actions.clone()
            future = counterfactual(kind, actions[:, context - 1:].cpu().numpy(), origin)
            varied[:, context - 1:] = torch.from_numpy(np.ascontiguousarray(future, np.float32)).to(device)
            generator.set_state(draws)
            out = model(frames, states, varied, return_masks=kind == "recorded",
                        return_transforms=kind == "recorded", generator=generator).finite()
            predicted = out.frames[:, context - 1:].float().clamp(0, 1)
            energy[kind].append(motion_energy(last, predicted).cpu())
            action_psnr[kind].append(psnr(predicted, frames[:, context:]).cpu())
            if kind == "recorded":
                recorded_ssim.append(ssim(predicted, frames[:, context:]).cpu())
            if kind == "recorded" and out.masks is not None:
                masks, transforms = out.masks[:, context - 1:].float(), out.transforms[:, context - 1:].float()
                moved = (frames[:, context:] - last).abs().amax(dim=2)
                still, moving = (moved < STATIC).float(), (moved > CHANGING).float()
                background = masks[:, :, 0]
                in_place = background + _identity_weight(model, masks, transforms)
                static.append(torch.stack([(background * still).sum(), still.sum()]).cpu())
                changing.append(torch.stack([(background * moving).sum(), moving.sum()]).cpu())
                copy.append(torch.stack([(in_place * still).sum(), still.sum()]).cpu())
                nyquist.append(nyquist_share(masks).flatten().cpu())

    def per_step(values: list[torch.Tensor]) -> tuple[float, ...]:
        return tuple(torch.cat(values).mean(0).tolist())

    def ratio(parts: list[torch.Tensor]) -> float | None:
        total = torch.stack(parts).sum(0) if parts else None
        return None if total is None or total[1] == 0 else float(total[0] / total[1])

    recorded = StepMetrics(per_step(action_psnr["recorded"]), per_step(recorded_ssim))
    return recorded, Fidelity({k: per_step(v) for k, v in energy.items()},
                              {k: per_step(v) for k, v in action_psnr.items()}, ratio(static), ratio(changing),
                              ratio(copy), float(torch.cat(nyquist).mean()) if nyquist else None)


@dataclass(frozen=True)
class EvalOptions:
    horizon: int = option(18, "predicted steps (the paper tests to 18)", low=1)
    batch_size: int = option(32, "sequences per forward pass", low=1)
    device: str = option("cpu", "torch device")
    stride: int = option(0, "frames between the test windows of an episode; 0: one window per episode, its "
                            "first (the paper's protocol)", low=0)
    samples: int = option(0, "futures imagined per window (a stochastic model's latent drawn from the prior "
                             "for each): best, mean and worst of them per step; 0: none", low=0, high=10_000)
    reference: str | None = option(None, "another checkpoint scored on the same windows beside it (e.g. the "
                                         "deterministic model trained alike)")

    def __post_init__(self) -> None:
        check(self)


def evaluate(checkpoint: Path, data: list[Path], options: EvalOptions = EvalOptions(),
             progress: bool = False) -> EvalReport:
    """Per-step metrics of the model and copy-last-frame, and the fidelity figures, per object set; ``progress``
    shows a bar per pass on stderr."""
    horizon, batch_size, device = options.horizon, options.batch_size, options.device
    model = load_model(model_path(checkpoint), device)
    config = model.config
    baseline = build_model(ModelConfig.for_name("copy", config.preset, image_size=config.image_size,
                                                state_dim=config.state_dim, action_dim=config.action_dim,
                                                context_frames=config.context_frames)).to(device)
    reference = load_model(model_path(options.reference), device) if options.reference else None
    if reference is not None and (reference.config.context_frames, reference.config.image_size) != \
            (config.context_frames, config.image_size):
        raise InputError(f"reference {options.reference} takes {reference.config.context_frames} context frames "
                         f"of {reference.config.image_size} px, {checkpoint} {config.context_frames} of "
                         f"{config.image_size}: they cannot be scored on the same windows")
    length = config.context_frames + horizon
    groups: dict[str, GroupResult] = {}
    for root in data:
        for group in object_groups(root):
            dataset = ShardDataset(root, length, "all", stride=options.stride or ONE_WINDOW_PER_EPISODE,
                                   objects=None if group == "all" else group)
            if len(dataset) == 0:
                continue
            key = group if group not in groups else f"{group}:{root.name}"
            dev = torch.device(device)
            label = {what: f"{key}: {what}" if progress else None
                     for what in ("model", "copy", "samples", "reference")}
            try:
                if config.kind == "copy":  # no actions to vary
                    scores = per_step_metrics(model, dataset, config.context_frames, batch_size, dev, label["model"])
                    counterfactuals = None
                else:
                    scores, counterfactuals = model_metrics(model, dataset, config.context_frames, batch_size, dev,
                                                            label["model"])
                groups[key] = GroupResult(
                    str(root), len(dataset), scores,
                    per_step_metrics(baseline, dataset, config.context_frames, batch_size, dev, label["copy"]),
                    counterfactuals,
                    sample_metrics(model, dataset, config.context_frames, options.samples, dev, label["samples"])
                    if options.samples else None,
                    per_step_metrics(reference, dataset, config.context_frames, batch_size, dev, label["reference"])
                    if reference is not None else None)
            except InputError as error:  # a model that answers NaN: name it and the data
                raise InputError(f"{checkpoint} on {root} ({key} objects): {error}") from None
    if not groups:
        raise InputError(f"no episode of at least {length} frames (context {config.context_frames} + "
                         f"horizon {horizon}) in {[str(d) for d in data]}")
    return EvalReport(str(checkpoint), config.name, config.preset, horizon, groups, reference=options.reference,
                      reference_model=reference.config.name if reference is not None else None)


def metrics_table(results: EvalReport) -> str:
    """PSNR / SSIM per step, model against copy-last-frame (and the reference, and best/mean/worst of the
    samples, where asked for), as a plain-text table."""
    lines = []
    for group, values in results.groups.items():
        lines.append(f"{group} objects ({values.sequences} sequences)")
        columns = {"PSNR model": values.model.psnr, "PSNR copy": values.copy.psnr}
        if values.reference is not None:
            columns["PSNR reference"] = values.reference.psnr
        if values.samples is not None:
            columns.update({f"PSNR {k}-of-{values.samples.samples}": v for k, v in values.samples.psnr.items()})
            if values.samples.posterior_psnr is not None:
                columns["PSNR posterior"] = values.samples.posterior_psnr
                columns["PSNR other's posterior"] = values.samples.other_posterior_psnr
        columns.update({"SSIM model": values.model.ssim, "SSIM copy": values.copy.ssim})
        if values.reference is not None:
            columns["SSIM reference"] = values.reference.ssim
        if values.samples is not None:
            columns.update({f"SSIM {k}-of-{values.samples.samples}": v for k, v in values.samples.ssim.items()})
        lines.append("step  " + "  ".join(columns))
        for t in range(len(values.model.psnr)):
            cells = [f"{v[t]:{len(name)}.{2 if name.startswith('PSNR') else 3}f}" for name, v in columns.items()]
            lines.append(f"{t + 1:>4}  " + "  ".join(cells))
        if values.samples is not None:
            s = values.samples
            at = min(QUOTED_STEP, len(s.spread))
            lines.append(f"samples: spread/error at step {at} {s.spread[at - 1]:.4f}/{s.error[at - 1]:.4f}, "
                         f"their correlation over windows {s.spread_error_correlation:.2f}, truth beyond every "
                         f"sample {s.truth_outside:.2f} (calibrated {2 / (s.samples + 1):.2f}), rank histogram "
                         f"{list(s.rank_histogram)}")
    return "\n".join(lines)


def plot_metrics(results: EvalReport, path: Path) -> None:
    """PSNR and SSIM against the time step, like the paper's figures, written atomically."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vidpred_ros.fileio import atomic_write

    figure, axes = plt.subplots(1, 2, figsize=(10, 4))
    for group, values in results.groups.items():
        steps = np.arange(1, len(values.model.psnr) + 1)
        for metric, axis in zip(("psnr", "ssim"), axes, strict=True):
            line, = axis.plot(steps, getattr(values.model, metric), marker="o", ms=3,
                              label=f"{results.model} ({group})")
            axis.plot(steps, getattr(values.copy, metric), ls="--", color=line.get_color(),
                      label=f"copy last frame ({group})")
            if values.reference is not None:
                axis.plot(steps, getattr(values.reference, metric), ls="-.", marker="s", ms=3,
                          label=f"{results.reference_model} ({group})")
            if values.samples is not None:
                sampled = getattr(values.samples, metric)
                axis.fill_between(steps, sampled["worst"], sampled["best"], color=line.get_color(), alpha=0.15,
                                  label=f"worst to best of {values.samples.samples} ({group})")
                axis.plot(steps, sampled["mean"], ls=":", color=line.get_color(),
                          label=f"mean of {values.samples.samples} ({group})")
    for axis, label in zip(axes, ("PSNR (dB)", "SSIM"), strict=True):
        axis.set_xlabel("time step")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    figure.suptitle(f"{results.model} / {results.preset}: per-step prediction quality")
    figure.tight_layout()
    atomic_write(Path(path), lambda tmp: figure.savefig(tmp, format="png", dpi=110))
    plt.close(figure)
