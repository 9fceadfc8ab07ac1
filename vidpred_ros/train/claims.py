"""`vidpred claims`: the paper's comparison on our data, in one command.

Trains CDNA, DNA, STP, the raw-pixel and difference ablations and CDNA without
actions on the same seen-object shards with the same settings, evaluates each
on seen and novel objects against copy-last-frame (with counterfactual actions
and where the masks copy), and prints one table and the paper's claims as
targets. Runs resume, so an interrupted comparison continues where it stopped.

A stochastic model in the list (``cdna-sv2p``) is trained alike (its SV2P
phases from the same settings) and evaluated with ``samples`` futures per
window beside its deterministic counterpart (``cdna``) on the same windows; its
claims (best of S above the deterministic model, the mean of S near it, samples
that spread where the outcome does) join the targets.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vidpred_ros.options import check, option
from vidpred_ros.train.config import TrainConfig
from vidpred_ros.train.evaluate import (
    EvalOptions,
    EvalReport,
    Fidelity,
    StepMetrics,
    evaluate,
)
from vidpred_ros.train.loop import train
from vidpred_ros.train.metrics import QUOTED_STEP, relative_motion
from vidpred_ros.train.run_folder import RunFolder

MODELS = ("cdna", "dna", "stp", "raw", "diff", "cdna-noaction")
MOTION_MODELS = ("cdna", "dna", "stp")


@dataclass(frozen=True)
class ClaimsOptions:
    config: str = option("cdna-small-cpu", "shared training settings (a shipped name or a YAML file); the model "
                                           "is set per run")
    models: tuple[str, ...] = option(MODELS, "comma-separated models to train and compare")
    horizon: int = option(18, "predicted steps in the evaluation", low=QUOTED_STEP)
    samples: int = option(100, "futures per window for the stochastic models' best, mean and worst", low=1)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class Target:
    """One of the paper's claims, as a number and a threshold."""

    claim: str
    value: float
    threshold: float
    met: bool

    def __post_init__(self) -> None:
        # The checks compare NumPy scalars; JSON takes Python's own float and bool only.
        object.__setattr__(self, "value", float(self.value))
        object.__setattr__(self, "threshold", float(self.threshold))
        object.__setattr__(self, "met", bool(self.met))

    def line(self) -> str:
        """The target as a table prints it: met or MISSED, the claim, its value and threshold."""
        return f"{'met' if self.met else 'MISSED':<6} {self.claim}: {self.value:.3f} (target {self.threshold:g})"


@dataclass(frozen=True)
class ClaimsReport:
    iterations: int
    preset: str
    horizon: int
    results: dict[str, EvalReport]   # by model name
    targets: tuple[Target, ...] = ()
    plot: str | None = None           # the PNG of the curves, where one was written


def deterministic_counterpart(name: str) -> str:
    """The model a stochastic one is compared with: its name without the latent's suffixes."""
    return "-".join(part for part in name.split("-") if part not in ("sv2p", "tv"))


def run_claims(train_data: Path, test_data: list[Path], out: Path, base: TrainConfig,
               models: tuple[str, ...] = MODELS, horizon: int = 18, progress: bool = True,
               samples: int = 100) -> ClaimsReport:
    rows: dict[str, EvalReport] = {}
    checkpoints: dict[str, Path] = {}
    # Deterministic models first: each stochastic one is evaluated beside its counterpart's checkpoint.
    for name in sorted(models, key=lambda m: deterministic_counterpart(m) != m):
        run = RunFolder(Path(out) / name)
        config = dataclasses.replace(base, model=name, data=str(train_data), out=str(run.root))
        if not run.finished(config.iterations):
            train(config, resume=run.latest() is not None, progress=progress)
        checkpoints[name] = run.latest_model()
        options = EvalOptions(horizon=horizon)
        if deterministic_counterpart(name) != name:
            reference = checkpoints.get(deterministic_counterpart(name))
            options = EvalOptions(horizon=horizon, samples=samples,
                                  reference=None if reference is None else str(reference))
        rows[name] = evaluate(checkpoints[name], test_data, options, progress=progress)
    return ClaimsReport(base.iterations, base.preset, horizon, {m: rows[m] for m in models}, tuple(targets(rows)))


def targets(results: dict[str, EvalReport]) -> list[Target]:
    """The paper's qualitative claims, checked on whatever models the comparison holds."""
    out = []
    at = QUOTED_STEP - 1
    for name in (m for m in MOTION_MODELS if m in results):
        for group, g in results[name].groups.items():
            psnr_margin = min(np.subtract(g.model.psnr, g.copy.psnr))
            ssim_margin = min(np.subtract(g.model.ssim, g.copy.ssim))
            out.append(Target(f"{name} beats copy-last-frame at every step ({group}): worst PSNR margin, dB",
                              float(psnr_margin), 0.0, psnr_margin > 0))
            out.append(Target(f"{name} beats copy-last-frame at every step ({group}): worst SSIM margin",
                              float(ssim_margin), 0.0, ssim_margin > 0))
        ablations = [a for a in ("raw", "diff") if a in results]
        if ablations:
            gaps = {group: float(np.mean(g.model.psnr) - max(np.mean(results[a].groups[group].model.psnr)
                                                                for a in ablations))
                    for group, g in results[name].groups.items()}
            for group, gap in gaps.items():
                out.append(Target(f"{name} beats {'/'.join(ablations)} ({group}): mean PSNR gap, dB", gap, 3.0,
                                  gap >= 3.0))
            if {"seen", "novel"} <= set(gaps):
                out.append(Target(f"{name}'s gap over {'/'.join(ablations)} is larger on novel objects: "
                                  "novel minus seen, dB", gaps["novel"] - gaps["seen"], 0.0,
                                  gaps["novel"] > gaps["seen"]))
        for group, g in results[name].groups.items():
            f = g.fidelity
            relative = relative_motion(f.motion_energy)
            zero, more = relative["zero"], relative["scale:1.5"]
            out.append(Target(f"{name}: zero action moves the scene little ({group}): motion energy at step "
                              f"{QUOTED_STEP} relative to the recorded actions'", zero, 0.3, zero <= 0.3))
            out.append(Target(f"{name}: 1.5x the actions moves it more ({group}): relative motion energy at step "
                              f"{QUOTED_STEP}", more, 1.3, more >= 1.3))
            best = min(np.subtract(f.action_psnr["recorded"], np.maximum(f.action_psnr["zero"],
                                                                            f.action_psnr["scale:1.5"])))
            out.append(Target(f"{name}: the recorded actions predict best at every step ({group}): worst PSNR "
                              "margin over zero and 1.5x, dB", float(best), 0.0, best > 0))
            if f.background_static is not None:
                out.append(Target(f"{name}: the background mask picks out the static background ({group}): mean "
                                  "background mask on static pixels", f.background_static, 0.9,
                                  f.background_static >= 0.9))
                out.append(Target(f"{name}: masks free of parity artefacts ({group}): Nyquist share of the mask "
                                  "spectrum", f.mask_nyquist, 0.05, f.mask_nyquist < 0.05))
        blind = f"{name}-noaction"
        if blind in results:
            for group, g in results[name].groups.items():
                loss = g.model.psnr[at] - results[blind].groups[group].model.psnr[at]
                out.append(Target(f"{name} without actions is worse at step {QUOTED_STEP} ({group}): PSNR loss, dB",
                                  float(loss), 1.0, loss >= 1.0))
    for name, result in results.items():
        out += stochastic_targets(name, result)
    return out


#: The steps where a stochastic model's best sample should be clearly better than one blurred future.
LATE_STEPS = slice(4, 10)


def stochastic_targets(name: str, result: EvalReport) -> list[Target]:
    """A stochastic model's claims against the deterministic model scored beside it (SV2P, SAVP)."""
    out = []
    for group, g in result.groups.items():
        if g.samples is None or g.samples.samples < 2:
            continue
        s = g.samples
        if g.reference is not None:
            versus = result.reference_model
            late = min(np.subtract(s.psnr["best"], g.reference.psnr)[LATE_STEPS])
            out.append(Target(f"{name}: the best of {s.samples} beats {versus} at steps 5-10 ({group}): worst PSNR "
                              "margin, dB", float(late), 1.0, late >= 1.0))
            mean = min(np.subtract(s.psnr["mean"], g.reference.psnr))
            out.append(Target(f"{name}: the mean of {s.samples} stays near {versus} ({group}): worst PSNR margin at "
                              "any step, dB", float(mean), -0.5, mean >= -0.5))
        out.append(Target(f"{name}: samples spread where the prediction errs ({group}): Spearman correlation of "
                          f"spread and error over the windows at step {QUOTED_STEP}", s.spread_error_correlation,
                          0.3, s.spread_error_correlation >= 0.3))
        out.append(Target(f"{name}: the truth lies among the samples ({group}): share of windows whose motion at step "
                          f"{QUOTED_STEP} is beyond every sample's (calibrated {2 / (s.samples + 1):.2f})",
                          s.truth_outside, 0.25, s.truth_outside <= 0.25))
    return out


def claims_table(summary: ClaimsReport) -> str:
    """Mean PSNR / SSIM over the horizon, PSNR at steps 1, 5, 10 and the last, how the models use their
    actions and masks, and the paper's claims as targets."""
    lines = [f"{summary.preset} preset, {summary.iterations} iterations, horizon {summary.horizon}",
             f"{'model':<14} {'objects':<7} {'PSNR mean':>9} {'@1':>6} {'@5':>6} {'@10':>6} {'@last':>6} "
             f"{'SSIM mean':>9} {'zero/rec':>8} {'1.5x/rec':>8} {'bg static':>9} {'copy static':>11} {'nyquist':>7}"]
    copy_rows = {}
    for name, result in summary.results.items():
        for group, values in result.groups.items():
            copy_rows[group] = values.copy
            lines.append(_row(name, group, values.model, values.fidelity))
            if values.samples is not None:
                for kind in ("best", "mean", "worst"):
                    picked = StepMetrics(values.samples.psnr[kind], values.samples.ssim[kind])
                    lines.append(_row(f"  {kind} of {values.samples.samples}", group, picked, None))
    for group, values in copy_rows.items():
        lines.append(_row("copy", group, values, None))
    lines.append("")
    lines += [t.line() for t in summary.targets]
    return "\n".join(lines)


def _row(name: str, group: str, values: StepMetrics, f: Fidelity | None) -> str:
    p, s = values.psnr, values.ssim
    row = (f"{name:<14} {group:<7} {np.mean(p):9.2f} {p[0]:6.2f} {p[min(4, len(p) - 1)]:6.2f} "
           f"{p[min(QUOTED_STEP - 1, len(p) - 1)]:6.2f} {p[-1]:6.2f} {np.mean(s):9.3f}")
    if f is None:
        return row
    relative = relative_motion(f.motion_energy)
    extras = [f"{relative['zero']:8.2f}", f"{relative['scale:1.5']:8.2f}"]
    if f.background_static is not None:
        extras += [f"{f.background_static:9.3f}", f"{f.copy_static:11.3f}", f"{f.mask_nyquist:7.3f}"]
    else:
        extras += [f"{'-':>9}", f"{'-':>11}", f"{'-':>7}"]
    return row + " " + " ".join(extras)


def plot_claims(summary: ClaimsReport, path: Path) -> None:
    """PSNR per step of every model and copy-last-frame (one panel per object set), and CDNA's motion
    energy under the three action sets, written atomically."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vidpred_ros.fileio import atomic_write

    groups = sorted({g for r in summary.results.values() for g in r.groups})
    figure, axes = plt.subplots(1, len(groups) + 1, figsize=(5 * (len(groups) + 1), 4))
    for axis, group in zip(axes, groups, strict=False):  # the last axis is for motion
        copy = None
        for name, result in summary.results.items():
            if group in result.groups:
                values = result.groups[group]
                steps = np.arange(1, len(values.model.psnr) + 1)
                axis.plot(steps, values.model.psnr, marker="o", ms=3, label=name)
                copy = values.copy
        if copy is not None:
            axis.plot(steps, copy.psnr, ls="--", color="k", label="copy last frame")
        axis.set(title=f"{group} objects", xlabel="time step", ylabel="PSNR (dB)")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    motion = next((n for n in MOTION_MODELS if n in summary.results), None)
    if motion is not None:
        f = next(iter(summary.results[motion].groups.values())).fidelity
        for kind, values in f.motion_energy.items():
            axes[-1].plot(np.arange(1, len(values) + 1), values, marker="o", ms=3, label=kind)
        axes[-1].set(title=f"{motion}: mean |prediction - last frame|", xlabel="time step", ylabel="motion energy")
        axes[-1].grid(alpha=0.3)
        axes[-1].legend(fontsize=7)
    figure.tight_layout()
    atomic_write(Path(path), lambda tmp: figure.savefig(tmp, format="png", dpi=110))
    plt.close(figure)
