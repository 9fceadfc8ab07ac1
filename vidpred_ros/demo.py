"""The README's first command, end to end: novel-object pushes -> shards -> shipped model -> GIF and metrics.

Uses the shipped sample bag of novel-object pushes (or simulates fresh ones with
``--simulate N``), converts it with the same code as ``vidpred bag2shards``,
evaluates the shipped model against copy-last-frame with the protocol of
``vidpred eval``, and writes the paper's counterfactual picture (recorded, no
motion, 1.5x motion) with ``vidpred predict``'s code.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import convert_all
from vidpred_ros.data.shards import load_episode
from vidpred_ros.errors import InputError
from vidpred_ros.fileio import atomic_write_text
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.train.evaluate import evaluate, metrics_table, plot_metrics
from vidpred_ros.train.pictures import predict_sequences, write_video

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_BAG = ROOT / "bags" / "sample_novel"
DEFAULT_MODEL = ROOT / "models" / "cdna_small.safetensors"


def run_demo(out: Path, bag: Path | None = None, checkpoint: Path | None = None, simulate_pushes: int = 0,
             horizon: int = 10, seed: int = 0, progress: bool = False) -> dict[str, Any]:
    start = time.perf_counter()
    out = Path(out)
    checkpoint = Path(checkpoint or DEFAULT_MODEL)
    if not checkpoint.is_file():
        raise InputError(f"model {checkpoint} does not exist (the shipped default is {DEFAULT_MODEL})")
    if simulate_pushes:
        from vidpred_ros.sim.record import simulate
        bag = out / "novel_pushes"
        shutil.rmtree(bag, ignore_errors=True)
        simulate(bag, simulate_pushes, objects="novel", seed=seed, workers=2, progress=progress)
    bag = Path(bag or SAMPLE_BAG)
    model = load_model(checkpoint)
    shards = out / "shards"
    shutil.rmtree(shards, ignore_errors=True)  # the demo always converts afresh
    convert_all([bag], shards, ConversionOptions(image_size=model.config.image_size), progress=progress)
    results = evaluate(checkpoint, [shards], horizon=horizon)
    table = metrics_table(results)
    atomic_write_text(out / "metrics.txt", table + "\n")
    atomic_write_text(out / "metrics.json", json.dumps(results, indent=1) + "\n")
    plot_metrics(results, out / "metrics.png")
    episode = load_episode(shards, 0)
    action_sets = ["recorded", "zero", "scale:1.5"]
    rows, _ = predict_sequences(model, episode.images, episode.states, episode.actions, action_sets, horizon)
    write_video(out / "demo.gif", rows)
    return {"bag": str(bag), "model": str(checkpoint), "table": table, "gif": str(out / "demo.gif"),
            "plot": str(out / "metrics.png"), "metrics": str(out / "metrics.json"),
            "gif_columns": ["ground truth", *action_sets, "background mask", "top mask"],
            "seconds": time.perf_counter() - start}
