"""Throughput of planning-shaped rollouts against the machine's own dense-conv speed.

Speed targets are judged here, by figures printed as JSON, never by timed tests.
The reference is a 5x5 convolution of the model's heaviest ConvLSTM gate shape
at the same batch, timed in the same process, so the ratio says how close the
model gets to what the hardware does on its dominant operation.
"""

from __future__ import annotations

import contextlib
import statistics
import time
from typing import Any, Callable

import torch
import torch.nn.functional as F

from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.flops import ENCODER_LAYERS, macs_per_frame
from vidpred_ros.model.network import build_model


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


def run_benchmark(model_name: str, preset: str, candidates: int, horizon: int, device: str = "cpu",
                  warmup: int = 1, repeats: int = 3, bf16: bool = False, compare_independent: bool = True,
                  seed: int = 0) -> dict[str, Any]:
    """Time ``rollout`` of N candidates from one context.

    With ``compare_independent`` it also times the same candidates with unshared
    contexts (one batched forward, every candidate warming up on its own copy)
    and as N separate one-candidate rollout calls.
    """
    dev = torch.device(device)
    config = ModelConfig.for_name(model_name, preset)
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
        "model": config.name, "preset": preset, "device": str(dev), "bf16": bf16,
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
    if compare_independent:
        unshared = timer(independent, warmup, repeats)
        result["independent_median_s"] = unshared
        result["shared_speedup"] = unshared / seconds
        separate = timer(separate_calls, 0, 1)
        result["separate_calls_s"] = separate
        result["batched_speedup_over_separate_calls"] = separate / seconds
    return result
