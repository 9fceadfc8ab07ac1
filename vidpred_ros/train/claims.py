"""`vidpred claims`: the paper's comparison on our data, in one command.

Trains the small preset of CDNA, DNA, STP and the raw-pixel and difference
ablations on the same seen-object shards with the same settings, evaluates each
on seen and novel objects against copy-last-frame, and prints one table. Runs
resume, so an interrupted comparison continues where it stopped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vidpred_ros.train.config import TrainConfig
from vidpred_ros.train.evaluate import evaluate
from vidpred_ros.train.loop import LAST, train

MODELS = ("cdna", "dna", "stp", "raw", "diff")


def run_claims(train_data: Path, test_data: list[Path], out: Path, base: TrainConfig, models=MODELS,
               horizon: int = 10, progress: bool = True) -> dict[str, Any]:
    rows: dict[str, Any] = {}
    for name in models:
        run = Path(out) / name
        config = TrainConfig.from_dict({**base.to_dict(), "model": name, "data": str(train_data), "out": str(run)})
        pointer = run / "checkpoints" / LAST
        done = pointer.is_file() and pointer.read_text().strip() == f"step-{config.iterations:08d}"
        if not done:
            train(config, resume=pointer.is_file(), progress=progress)
        checkpoint = run / "checkpoints" / pointer.read_text().strip() / "model.safetensors"
        rows[name] = evaluate(checkpoint, test_data, horizon=horizon)
    return {"iterations": base.iterations, "preset": base.preset, "horizon": horizon, "results": rows}


def claims_table(summary: dict[str, Any]) -> str:
    """Mean PSNR / SSIM over the horizon, and PSNR at steps 1, 5 and the last, per model and object set."""
    lines = [f"small preset, {summary['iterations']} iterations, horizon {summary['horizon']}",
             f"{'model':<8} {'objects':<7} {'PSNR mean':>9} {'@1':>6} {'@5':>6} {'@last':>6} {'SSIM mean':>9}"]
    copy_rows = {}
    for name, result in summary["results"].items():
        for group, values in result["groups"].items():
            copy_rows[group] = values["copy"]
            lines.append(_row(name, group, values["model"]))
    for group, values in copy_rows.items():
        lines.append(_row("copy", group, values))
    return "\n".join(lines)


def _row(name: str, group: str, values: dict[str, list[float]]) -> str:
    p, s = values["psnr"], values["ssim"]
    return f"{name:<8} {group:<7} {np.mean(p):9.2f} {p[0]:6.2f} {p[min(4, len(p) - 1)]:6.2f} {p[-1]:6.2f} {np.mean(s):9.3f}"
