"""The benchmark verbs: speed targets are judged by the figures these print (JSON), never by timed tests.

* ``vidpred bench``: planning-shaped rollouts against the machine's own dense-conv
  speed, a 5x5 convolution of the model's heaviest ConvLSTM gate shape at the
  same batch, timed in the same process;
* ``vidpred bench-plan``: seconds per CEM replanning step, scored like the node's service;
* ``vidpred bench-loader``: samples/s of the training data loader.
"""

from __future__ import annotations

import contextlib
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import torch.nn.functional as F

from vidpred_ros import assets
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.model.config import PRESETS, ModelChoice
from vidpred_ros.model.flops import ENCODER_LAYERS, macs_per_frame
from vidpred_ros.model.network import build_model
from vidpred_ros.options import check, option


def _timer(device: torch.device) -> Callable[[Callable[[], Any], int, int], float]:
    def median_seconds(run: Callable[[], Any], warmup: int, repeats: int) -> float:
        for _ in range(warmup):
            run()
        times = []
        for _ in range(repeats):
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            start = time.perf_counter()
            run()
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            times.append(time.perf_counter() - start)
        return statistics.median(times)
    return median_seconds


def dense_reference(batch: int, channels_in: int, channels_out: int, size: int, device: torch.device,
                    dtype: torch.dtype, warmup: int = 2, repeats: int = 5) -> dict[str, float]:
    """GFLOP/s of one 5x5 convolution and one square matmul on this device."""
    timer = _timer(device)
    x = torch.randn(batch, channels_in, size, size, device=device, dtype=dtype)
    w = torch.randn(channels_out, channels_in, 5, 5, device=device, dtype=dtype)
    conv_s = timer(lambda: F.conv2d(x, w, padding=2), warmup, repeats)
    conv_flop = 2 * batch * channels_out * channels_in * 25 * size * size
    n = 2048
    a = torch.randn(n, n, device=device, dtype=dtype)
    mm_s = timer(lambda: a @ a, warmup, repeats)
    return {"conv5x5_gflops": conv_flop / conv_s / 1e9, "matmul_gflops": 2 * n ** 3 / mm_s / 1e9,
            "conv_shape": [batch, channels_in, size, size, channels_out]}


@dataclass(frozen=True)
class BenchOptions(ModelChoice):
    """A planning-shaped rollout of fresh weights of ``model``/``preset``."""

    candidates: int = option(32, "candidate action sequences", low=1)
    horizon: int = option(10, "predicted steps per candidate", low=1)
    device: str = option("cpu", "torch device")
    warmup: int = option(1, "untimed runs first", low=0)
    repeats: int = option(3, "timed runs (the median is reported)", low=1)
    bf16: bool = option(False, "bf16 autocast")
    independent: bool = option(True, "also time the same candidates with unshared contexts and as separate calls")


def run_benchmark(options: BenchOptions, seed: int = 0) -> dict[str, Any]:
    """Time ``rollout`` of N candidates from one context.

    With ``independent`` it also times the same candidates with unshared
    contexts (one batched forward, every candidate warming up on its own copy)
    and as N separate one-candidate rollout calls.
    """
    o = options
    candidates, horizon, warmup, repeats, bf16 = o.candidates, o.horizon, o.warmup, o.repeats, o.bf16
    dev = torch.device(o.device)
    config = o.config()
    torch.manual_seed(seed)
    model = build_model(config).to(dev).eval()
    k, size = config.context_frames, config.image_size
    frames = torch.rand(k, config.image_channels, size, size, device=dev)
    states = torch.randn(k, config.state_dim, device=dev)
    context_actions = torch.randn(k - 1, config.action_dim, device=dev)
    actions = torch.randn(candidates, horizon, config.action_dim, device=dev)
    autocast = (torch.autocast(device_type=dev.type, dtype=torch.bfloat16) if bf16
                else contextlib.nullcontext())
    timer = _timer(dev)

    def shared() -> None:
        with torch.inference_mode(), autocast:
            model.rollout(frames, states, context_actions, actions, return_masks=False, return_transforms=False)

    def independent() -> None:
        # The same work without sharing: every candidate carries its own copy of the context.
        seq_frames = torch.cat([frames[None].expand(candidates, -1, -1, -1, -1),
                                frames[-1:][None].expand(candidates, horizon, -1, -1, -1)], dim=1)
        seq_states = states[:1][None].expand(candidates, k + horizon, -1)
        seq_actions = torch.cat([context_actions[None].expand(candidates, -1, -1), actions], dim=1)
        with torch.inference_mode(), autocast:
            model(seq_frames, seq_states, seq_actions)

    def separate_calls() -> None:
        with torch.inference_mode(), autocast:
            for n in range(candidates):
                model.rollout(frames, states, context_actions, actions[n:n + 1],
                              return_masks=False, return_transforms=False)

    seconds = timer(shared, warmup, repeats)
    macs = macs_per_frame(model)
    encoder = sum(v for name, v in macs.items() if name.split(".")[0] in ENCODER_LAYERS)
    # What the shared rollout actually executes: K-1 context steps and the first
    # step's encoder at batch 1, everything else at batch N.
    executed = (k - 1) * macs["total"] + encoder + candidates * (horizon * macs["total"] - encoder)
    frames_per_s = candidates * horizon / seconds
    result: dict[str, Any] = {
        "model": config.name, "preset": o.preset, "device": str(dev), "bf16": bf16,
        "torch_threads": torch.get_num_threads(), "candidates": candidates, "horizon": horizon,
        "warmup": warmup, "repeats": repeats,
        "rollout_median_s": seconds, "frames_per_s": frames_per_s,
        "gmac_per_frame": macs["total"] / 1e9,
        "achieved_gflops": 2 * executed / seconds / 1e9 if macs["total"] else 0.0,
    }
    if macs["total"]:
        s = config.lstm_sizes
        lstm7_in = s[6] + s[5] + (s[1] if config.skips else 0)
        reference = dense_reference(candidates, lstm7_in, 4 * s[6], size // 2, dev,
                                    torch.bfloat16 if bf16 else torch.float32)
        result.update(reference)
        result["ratio_to_conv5x5"] = result["achieved_gflops"] / reference["conv5x5_gflops"]
    if o.independent:
        unshared = timer(independent, warmup, repeats)
        result["independent_median_s"] = unshared
        result["shared_speedup"] = unshared / seconds
        separate = timer(separate_calls, 0, 1)
        result["separate_calls_s"] = separate
        result["batched_speedup_over_separate_calls"] = separate / seconds
    return result


@dataclass(frozen=True)
class PlanBenchOptions:
    checkpoint: str | None = option(None, "model (default: the shipped one)")
    model: str = option("cdna", "with --preset: time fresh weights of this model")
    preset: str | None = option(None, "time a fresh model of this preset instead of a checkpoint",
                                choices=tuple(sorted(PRESETS)))
    samples: tuple[int, ...] = option((100, 200, 400), "CEM samples per iteration, comma-separated", low=1)
    plans: tuple[str, ...] = option(("4x2", "5x3"), "distinct actions x action repeat, comma-separated")
    iterations: int = option(3, "CEM iterations", low=1)
    repeats: int = option(3, "timed replans per setting (the median is reported)", low=1)
    chunk_size: int = option(64, "candidates imagined at once", low=1)
    device: str = option("cpu", "torch device")

    def __post_init__(self) -> None:
        check(self)

    def plan_shapes(self) -> list[tuple[int, int]]:
        try:
            shapes = [tuple(int(v) for v in text.split("x")) for text in self.plans]
        except ValueError:
            shapes = []
        if not shapes or any(len(s) != 2 or min(s) < 1 for s in shapes):
            raise InputError(f"plans must look like 4x2,5x3 (distinct actions x repeat), got {list(self.plans)}")
        return shapes


def benchmark_planning(options: PlanBenchOptions) -> dict[str, Any]:
    """Seconds per replanning step (CEM iterations x samples x horizon, designated-pixel cost).

    The context is a real one: two frames of the first pushing task, through the
    node's context buffer. A preset other than the shipped checkpoint's is timed
    with fresh weights: speed does not need training.
    """
    from vidpred_ros.apps.plan_demo import planning_context
    from vidpred_ros.plan.mpc import PlannerOptions, VisualMPC
    from vidpred_ros.serve.core import PredictorCore, ServeOptions

    o = options
    shapes = o.plan_shapes()
    model = build_model(ModelChoice(o.model, o.preset).config()) if o.preset else \
        load_model(assets.model_path(o.checkpoint))
    config = model.config
    core = PredictorCore(model, ServeOptions(device=o.device, max_candidate_steps=10**8, chunk_size=o.chunk_size))
    core.warm_up()
    moves, commanded, score = planning_context(core)
    rows = []
    for count in o.samples:
        for distinct, repeat in shapes:
            planner = PlannerOptions(samples=count, iterations=o.iterations, elites=min(10, count),
                                     distinct_actions=distinct, action_repeat=repeat, execute_steps=1)
            mpc = VisualMPC(moves, planner)
            mpc.plan(commanded, score)  # warm-up at this batch size
            seconds = float(np.median([mpc.plan(commanded, score).seconds for _ in range(o.repeats)]))
            frames = count * o.iterations * distinct * repeat
            rows.append({"samples": count, "iterations": o.iterations, "distinct_actions": distinct,
                         "action_repeat": repeat, "horizon": distinct * repeat, "seconds_per_replan": seconds,
                         "predicted_frames_per_replan": frames, "predicted_frames_per_s": frames / seconds})
    return {"model": f"{config.name}/{config.preset}", "device": o.device, "threads": torch.get_num_threads(),
            "chunk_size": o.chunk_size, "results": rows}


@dataclass(frozen=True)
class LoaderBenchOptions:
    sequence_length: int = option(10, "frames per training window", low=2)
    batch_size: int = option(32, "windows per batch", low=1)
    workers: int = option(0, "DataLoader worker processes (lazy mode)", low=0)
    in_memory: bool = option(False, "hold the shards in memory and gather batches there")
    batches: int = option(50, "batches drawn", low=1)

    def __post_init__(self) -> None:
        check(self)


def benchmark_loader(root: str | Path, options: LoaderBenchOptions = LoaderBenchOptions(),
                     seed: int = 0) -> dict[str, Any]:
    """Samples per second drawn in shuffled batches, through a DataLoader or in-memory gathers."""
    o = options
    data = ShardDataset(root, sequence_length=o.sequence_length, split="all", in_memory=o.in_memory)
    generator = torch.Generator().manual_seed(seed)
    start = time.perf_counter()
    drawn = 0
    if o.in_memory:
        for _ in range(o.batches):
            batch = data.batch(torch.randint(len(data), (o.batch_size,), generator=generator))
            drawn += len(batch["frames"])
    else:
        loader = torch.utils.data.DataLoader(data, batch_size=o.batch_size, shuffle=True, num_workers=o.workers,
                                             generator=generator, persistent_workers=False)
        for index, batch in enumerate(loader):
            drawn += len(batch["frames"])
            if index + 1 == o.batches:
                break
    seconds = time.perf_counter() - start
    return {"dir": str(root), "windows": len(data), "sequence_length": o.sequence_length,
            "batch_size": o.batch_size, "workers": o.workers, "in_memory": o.in_memory, "samples": drawn,
            "seconds": seconds, "samples_per_s": drawn / seconds}
