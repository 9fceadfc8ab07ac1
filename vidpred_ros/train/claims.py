"""`vidpred claims`: the paper's comparison on our data, in one command.

Trains the small preset of CDNA, DNA, STP and the raw-pixel and difference
ablations on the same seen-object shards with the same settings, evaluates each
on seen and novel objects against copy-last-frame, and prints one table. Runs
resume, so an interrupted comparison continues where it stopped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vidpred_ros.options import check, option
from vidpred_ros.train.config import TrainConfig
from vidpred_ros.train.evaluate import EvalOptions, EvalReport, StepMetrics, evaluate
from vidpred_ros.train.loop import train
from vidpred_ros.train.run_folder import RunFolder

MODELS = ("cdna", "dna", "stp", "raw", "diff")


@dataclass(frozen=True)
class ClaimsOptions:
    config: str = option("cdna-small-cpu", "shared training settings (a shipped name or a YAML file); the model "
                                           "is set per run")
    models: tuple[str, ...] = option(MODELS, "comma-separated models to train and compare")
    horizon: int = option(10, "predicted steps in the evaluation", low=1)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class ClaimsReport:
    iterations: int
    preset: str
    horizon: int
    results: dict[str, EvalReport]   # by model name


def run_claims(train_data: Path, test_data: list[Path], out: Path, base: TrainConfig,
               models: tuple[str, ...] = MODELS, horizon: int = 10, progress: bool = True) -> ClaimsReport:
    rows: dict[str, EvalReport] = {}
    for name in models:
        run = RunFolder(Path(out) / name)
        config = TrainConfig.from_dict({**base.to_dict(), "model": name, "data": str(train_data),
                                        "out": str(run.root)})
        if not run.finished(config.iterations):
            train(config, resume=run.latest() is not None, progress=progress)
        rows[name] = evaluate(run.latest_model(), test_data, EvalOptions(horizon=horizon))
    return ClaimsReport(base.iterations, base.preset, horizon, rows)


def claims_table(summary: ClaimsReport) -> str:
    """Mean PSNR / SSIM over the horizon, and PSNR at steps 1, 5 and the last, per model and object set."""
    lines = [f"{summary.preset} preset, {summary.iterations} iterations, horizon {summary.horizon}",
             f"{'model':<8} {'objects':<7} {'PSNR mean':>9} {'@1':>6} {'@5':>6} {'@last':>6} {'SSIM mean':>9}"]
    copy_rows = {}
    for name, result in summary.results.items():
        for group, values in result.groups.items():
            copy_rows[group] = values.copy
            lines.append(_row(name, group, values.model))
    for group, values in copy_rows.items():
        lines.append(_row("copy", group, values))
    return "\n".join(lines)


def _row(name: str, group: str, values: StepMetrics) -> str:
    p, s = values.psnr, values.ssim
    return (f"{name:<8} {group:<7} {np.mean(p):9.2f} {p[0]:6.2f} {p[min(4, len(p) - 1)]:6.2f} {p[-1]:6.2f} "
            f"{np.mean(s):9.3f}")
