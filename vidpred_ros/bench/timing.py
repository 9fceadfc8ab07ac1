"""How the benchmarks time and what they time against: runs in turn, the machine's own dense-convolution
speed, and the machine itself (CPU features, what PyTorch dispatches to), printed beside every figure."""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Any, Callable

import torch
import torch.nn.functional as F

from vidpred_ros.model.device import native_bf16


def seconds(run: Callable[[], Any], device: torch.device) -> float:
    """One timed run; on a GPU the queued work is waited for on both sides."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    start = time.perf_counter()
    run()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter() - start


def timer(device: torch.device) -> Callable[[Callable[[], Any], int, int], float]:
    def median_seconds(run: Callable[[], Any], warmup: int, repeats: int) -> float:
        for _ in range(warmup):
            run()
        return statistics.median([seconds(run, device) for _ in range(repeats)])
    return median_seconds


def interleaved(runs: dict[str, Callable[[], Any]], device: torch.device, warmup: int,
                 repeats: int) -> dict[str, list[float]]:
    """Seconds of each run, timed in turn repeat by repeat: the machine's noise hits all of them alike."""
    for _ in range(warmup):
        for run in runs.values():
            run()
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            times[name].append(seconds(run, device))
    return times


def conv5x5_reference(batch: int, channels_in: int, channels_out: int, size: int, device: torch.device,
                      dtype: torch.dtype, layout: torch.memory_format,
                      calls: int = 4) -> tuple[Callable[[], Any], float, dict[str, Any]]:
    """The roofline the rollout can reach: ``calls`` 5x5 convolutions of the model's heaviest gate shape, in
    its memory layout, as a run to time beside it; returns the run, its FLOPs and what it is."""
    x = torch.randn(batch, channels_in, size, size, device=device, dtype=dtype).contiguous(memory_format=layout)
    w = torch.randn(channels_out, channels_in, 5, 5, device=device, dtype=dtype).contiguous(memory_format=layout)

    def run() -> None:
        for _ in range(calls):
            F.conv2d(x, w, padding=2)
    flop = calls * 2 * batch * channels_out * channels_in * 25 * size * size
    return run, flop, {"conv_shape": [batch, channels_in, size, size, channels_out],
                       "conv_layout": "channels_last" if layout == torch.channels_last else "nchw"}


def matmul_gflops(device: torch.device, dtype: torch.dtype, n: int = 2048) -> float:
    a = torch.randn(n, n, device=device, dtype=dtype)
    return 2 * n ** 3 / timer(device)(lambda: a @ a, 2, 5) / 1e9


def machine() -> dict[str, Any]:
    """What a figure depends on beside the code: the CPU, the features its kernels may use (AMX and AVX-512
    BF16 make bf16 fast), and what PyTorch dispatches to."""
    flags, name = set(), ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags") and not flags:
                flags = set(line.split(":", 1)[1].split())
            elif line.startswith("model name") and not name:
                name = line.split(":", 1)[1].strip()
    except OSError:
        pass
    wanted = ("avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16")
    return {"cpu": name, "cpu_features": [f for f in wanted if f in flags],
            "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "onednn_max_cpu_isa": os.environ.get("ONEDNN_MAX_CPU_ISA", "") or None,
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "") or None,
            "native_bf16": native_bf16(torch.device("cpu")),
            "cuda_device": torch.cuda.get_device_name() if torch.cuda.is_available() else None}
