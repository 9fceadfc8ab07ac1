"""`vidpred eval`: per-step PSNR and SSIM of a model and the copy-last-frame baseline.

Protocol (docs/metrics.md): the first window of context + horizon frames of
every test episode, predicted free-running from the recorded actions; metrics
per frame, averaged over sequences, reported per predicted step; episodes are
grouped by their ``objects`` (seen / novel) when the data says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.data.shards import load_manifest
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import Predictor, build_model
from vidpred_ros.options import check, option
from vidpred_ros.robot.vectors import counterfactual, counterfactual_origin
from vidpred_ros.train.metrics import motion_energy, nyquist_share, psnr, ssim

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
class GroupResult:
    data: str
    sequences: int
    model: StepMetrics
    copy: StepMetrics
    fidelity: Fidelity | None = None


@dataclass(frozen=True)
class EvalReport:
    checkpoint: str
    model: str
    preset: str
    horizon: int
    groups: dict[str, GroupResult]    # by object set ("seen", "novel", or "all")
    plot: str | None = None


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
    for batch in batches(dataset, batch_size, progress):
        frames, states, actions = (batch[k].to(device) for k in ("frames", "states", "actions"))
        predicted = model(frames, states, actions).finite().frames[:, context - 1:].float().clamp(0, 1)
        psnrs.append(psnr(predicted, frames[:, context:]).cpu())
        ssims.append(ssim(predicted, frames[:, context:]).cpu())
    return StepMetrics(tuple(torch.cat(psnrs).mean(0).tolist()), tuple(torch.cat(ssims).mean(0).tolist()))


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
def fidelity(model: Predictor, dataset: ShardDataset, context: int, batch_size: int,
             device: torch.device, progress: str | None = None) -> Fidelity:
    """Counterfactual motion and PSNR, and where the masks copy, over the dataset's windows."""
    energy = {kind: [] for kind in ACTION_SETS}
    action_psnr = {kind: [] for kind in ACTION_SETS}
    static, changing, copy, nyquist = [], [], [], []
    for batch in batches(dataset, batch_size, progress):
        frames, states, actions = (batch[k].to(device) for k in ("frames", "states", "actions"))
        last = frames[:, context - 1:context]
        origin = counterfactual_origin(states.cpu().numpy(), actions.cpu().numpy(), context)
        for kind in ACTION_SETS:
            varied = actions.clone()
            future = counterfactual(kind, actions[:, context - 1:].cpu().numpy(), origin)
            varied[:, context - 1:] = torch.from_numpy(np.ascontiguousarray(future, np.float32)).to(device)
            out = model(frames, states, varied, return_masks=kind == "recorded",
                        return_transforms=kind == "recorded").finite()
            predicted = out.frames[:, context - 1:].float().clamp(0, 1)
            energy[kind].append(motion_energy(last, predicted).cpu())
            action_psnr[kind].append(psnr(predicted, frames[:, context:]).cpu())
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

    return Fidelity({k: per_step(v) for k, v in energy.items()}, {k: per_step(v) for k, v in action_psnr.items()},
                    ratio(static), ratio(changing), ratio(copy),
                    float(torch.cat(nyquist).mean()) if nyquist else None)


@dataclass(frozen=True)
class EvalOptions:
    horizon: int = option(18, "predicted steps (the paper tests to 18)", low=1)
    batch_size: int = option(32, "sequences per forward pass", low=1)
    device: str = option("cpu", "torch device")
    stride: int = option(0, "frames between the test windows of an episode; 0: one window per episode, its "
                            "first (the paper's protocol)", low=0)

    def __post_init__(self) -> None:
        check(self)


def evaluate(checkpoint: Path, data: list[Path], options: EvalOptions = EvalOptions(),
             progress: bool = False) -> EvalReport:
    """Per-step metrics of the model and copy-last-frame, and the fidelity figures, per object set; ``progress``
    shows a bar per pass on stderr."""
    horizon, batch_size, device = options.horizon, options.batch_size, options.device
    model = load_model(checkpoint, device)
    config = model.config
    baseline = build_model(ModelConfig.for_name("copy", config.preset, image_size=config.image_size,
                                                state_dim=config.state_dim, action_dim=config.action_dim,
                                                context_frames=config.context_frames)).to(device)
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
            label = {what: f"{key}: {what}" if progress else None for what in ("model", "copy", "counterfactuals")}
            try:
                groups[key] = GroupResult(
                    str(root), len(dataset),
                    per_step_metrics(model, dataset, config.context_frames, batch_size, dev, label["model"]),
                    per_step_metrics(baseline, dataset, config.context_frames, batch_size, dev, label["copy"]),
                    fidelity(model, dataset, config.context_frames, batch_size, dev, label["counterfactuals"])
                    if config.kind != "copy" else None)
            except InputError as error:  # a model that answers NaN: name it and the data
                raise InputError(f"{checkpoint} on {root} ({key} objects): {error}") from None
    if not groups:
        raise InputError(f"no episode of at least {length} frames (context {config.context_frames} + "
                         f"horizon {horizon}) in {[str(d) for d in data]}")
    return EvalReport(str(checkpoint), config.name, config.preset, horizon, groups)


def metrics_table(results: EvalReport) -> str:
    """PSNR / SSIM per step, model against copy-last-frame, as a plain-text table."""
    lines = []
    for group, values in results.groups.items():
        lines.append(f"{group} objects ({values.sequences} sequences)")
        lines.append("step  PSNR model  PSNR copy  SSIM model  SSIM copy")
        for t, (pm, pc, sm, sc) in enumerate(zip(values.model.psnr, values.copy.psnr,
                                                 values.model.ssim, values.copy.ssim, strict=True)):
            lines.append(f"{t + 1:>4}  {pm:10.2f}  {pc:9.2f}  {sm:10.3f}  {sc:9.3f}")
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
    for axis, label in zip(axes, ("PSNR (dB)", "SSIM"), strict=True):
        axis.set_xlabel("time step")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    figure.suptitle(f"{results.model} / {results.preset}: per-step prediction quality")
    figure.tight_layout()
    atomic_write(Path(path), lambda tmp: figure.savefig(tmp, format="png", dpi=110))
    plt.close(figure)
