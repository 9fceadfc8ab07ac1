"""The README's first command, end to end: novel-object pushes -> shards -> shipped model -> GIF and metrics.

Uses the shipped sample bag of novel-object pushes (or simulates fresh ones with
``--simulate N``), converts it with the same code as ``vidpred bag2shards``,
evaluates the shipped model against copy-last-frame with the protocol of
``vidpred eval``, and writes the paper's counterfactual picture (recorded, no
motion, 1.5x motion) with ``vidpred predict``'s code.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vidpred_ros import assets
from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import convert_all
from vidpred_ros.data.shards import load_episode
from vidpred_ros.fileio import atomic_write_text
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.options import check, option
from vidpred_ros.pictures.counterfactual import COUNTERFACTUALS, predict_sequences, write_video
from vidpred_ros.train.evaluate import (
    EvalOptions,
    evaluate,
    metrics_table,
    plot_metrics,
)
from vidpred_ros.typed_json import to_text


@dataclass(frozen=True)
class DemoOptions:
    bag: str | None = option(None, "rosbag2 of pushes (default: the shipped novel-object sample)")
    checkpoint: str | None = option(None, "model: a .safetensors file or a shipped name (default: cdna_small)")
    simulate: int = option(0, "simulate N fresh novel-object pushes instead of using the sample bag", low=0)
    horizon: int = option(10, "predicted steps", low=1)
    seed: int = option(0, "simulation seed", low=0)

    def __post_init__(self) -> None:
        check(self)


def run_demo(out: Path, options: DemoOptions = DemoOptions(), progress: bool = False) -> dict[str, Any]:
    start = time.perf_counter()
    out = Path(out)
    checkpoint = assets.model_path(options.checkpoint)
    if options.simulate:
        from vidpred_ros.sim.record import SimulationOptions, simulate
        bag = out / "novel_pushes"
        shutil.rmtree(bag, ignore_errors=True)
        simulate(bag, SimulationOptions(pushes=options.simulate, objects="novel", seed=options.seed, workers=2),
                 progress=progress)
    else:
        bag = Path(options.bag) if options.bag else assets.sample_bag("novel")
    model = load_model(checkpoint)
    shards = out / "shards"
    shutil.rmtree(shards, ignore_errors=True)  # the demo always converts afresh
    convert_all([bag], shards, ConversionOptions(image_size=model.config.image_size), progress=progress)
    results = evaluate(checkpoint, [shards], EvalOptions(horizon=options.horizon), progress=progress)
    table = metrics_table(results)
    atomic_write_text(out / "metrics.txt", table + "\n")
    atomic_write_text(out / "metrics.json", to_text(results, indent=1) + "\n")
    plot_metrics(results, out / "metrics.png")
    episode = load_episode(shards, 0)
    picture = predict_sequences(model, episode.images, episode.states, episode.actions, COUNTERFACTUALS,
                                options.horizon)
    write_video(out / "demo.gif", picture)
    return {"bag": str(bag), "model": str(checkpoint), "table": table, "gif": str(out / "demo.gif"),
            "plot": str(out / "metrics.png"), "metrics": str(out / "metrics.json"),
            "gif_columns": picture.labels, "seconds": time.perf_counter() - start}
