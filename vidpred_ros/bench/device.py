"""`vidpred bench-device`: one device's figures in one JSON (for a GPU lent for minutes)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vidpred_ros.bench.plan import PlanBenchOptions, benchmark_planning
from vidpred_ros.bench.rollout import BenchOptions, run_benchmark
from vidpred_ros.bench.timing import machine
from vidpred_ros.bench.train import TrainBenchOptions, benchmark_training
from vidpred_ros.model.config import PRESETS
from vidpred_ros.model.device import native_bf16, resolve_device
from vidpred_ros.options import check, option


@dataclass(frozen=True)
class DeviceBenchOptions:
    """Everything one device's speed is quoted by, for a GPU lent for minutes: one command, one JSON."""

    device: str = option("cuda", "torch device")
    model: str = option("cdna", "model name")
    preset: str = option("paper", "layer widths", choices=tuple(sorted(PRESETS)))
    candidates: tuple[int, ...] = option((32, 100, 200, 800), "rollout batch sizes (horizon 10)", low=1)
    samples: int = option(200, "CEM samples of the planning step (3 iterations, 5 distinct actions x 3)", low=1)
    batch_size: int = option(32, "training batch", low=1)
    episodes: int = option(16, "synthetic training episodes of 30 frames (speed does not need real data)", low=2)
    iterations: int = option(8, "timed training iterations", low=1)
    bf16: bool = option(True, "bf16 autocast where the device has native bf16 (any CUDA GPU; CPUs with AMX "
                              "or AVX-512 BF16)")

    def __post_init__(self) -> None:
        check(self)


def benchmark_device(options: DeviceBenchOptions = DeviceBenchOptions()) -> dict[str, Any]:
    """Rollout frames/s at each batch size, one CEM replanning step, and training samples/s of one model on
    one device, beside the device's own dense-conv speed."""
    import tempfile

    from vidpred_ros.data.format import Episode, ShardMeta, SourceId
    from vidpred_ros.data.shards import write_manifest, write_shard
    from vidpred_ros.robot.vectors import POSE_FIELDS
    o = options
    device = resolve_device(o.device)
    bf16 = o.bf16 and native_bf16(device)
    rollouts = [run_benchmark(BenchOptions(o.model, o.preset, candidates=n, horizon=10, device=o.device, bf16=bf16,
                                           independent=False)) for n in o.candidates]
    planning = benchmark_planning(PlanBenchOptions(device=o.device, model=o.model, preset=o.preset,
                                                   samples=(o.samples,), plans=("5x3",), repeats=2,
                                                   precision="bf16" if bf16 else "fp32",
                                                   chunk_size=max(o.candidates) if device.type == "cuda" else 50))
    rng = np.random.default_rng(0)
    size = 64
    with tempfile.TemporaryDirectory() as folder:
        episodes = [Episode(rng.integers(0, 255, (30, size, size, 3), dtype=np.uint8),
                            rng.normal(size=(30, 5)).astype(np.float32), rng.normal(size=(30, 5)).astype(np.float32))
                    for _ in range(o.episodes)]
        write_shard(Path(folder), "synthetic", episodes, SourceId("synthetic", 0), ShardMeta(size, 10.0, POSE_FIELDS,
                                                                                               POSE_FIELDS), {})
        write_manifest(Path(folder))
        training = benchmark_training(folder, TrainBenchOptions(config=o.model, iterations=o.iterations),
                                      preset=o.preset, batch_size=o.batch_size, device=o.device, bf16=bf16,
                                      val_fraction=0.1)
    return {"device": str(device), **machine(), "model": f"{o.model}/{o.preset}", "bf16": bf16,
            "rollout": [{k: r[k] for k in ("candidates", "horizon", "frames_per_s", "achieved_gflops",
                                           "conv5x5_gflops", "ratio_to_conv5x5")} for r in rollouts],
            "cem_step": planning["results"][0], "training": training}
