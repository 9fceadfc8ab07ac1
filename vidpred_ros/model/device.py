"""Where a model runs and in what precision: one owner for device names, native bf16 and autocast.

The node, the trainer, the benchmarks and plan-demo all ask here, so "cuda" on a
machine without a GPU is refused with the same words everywhere, and bf16 is
taken only where the hardware multiplies it natively (emulated bf16 is slower
than fp32).
"""

from __future__ import annotations

import torch

from vidpred_ros.errors import InputError

PRECISIONS = ("fp32", "bf16")


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """The device a name means (``auto``: this process's GPU if there is one, else the CPU), or InputError
    if this machine does not have it."""
    if name == "auto":
        return torch.device(f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError) as error:
        raise InputError(f"device {name!r} is not a torch device: {error}") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"device {name!r}: CUDA is not available on this machine (torch {torch.__version__}, "
                         f"{'a CPU-only build' if torch.version.cuda is None else 'no GPU found'})")
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise InputError(f"device {name!r}: this machine has {torch.cuda.device_count()} GPU(s)")
    if device.type not in ("cpu", "cuda"):
        raise InputError(f"device {name!r}: only cpu and cuda are supported")
    return device


def native_bf16(device: torch.device) -> bool:
    """Whether bf16 matrix work is fast here: any CUDA GPU, or a CPU with AMX or AVX-512 BF16, where
    bf16 autocast trains the small preset 1.75x faster (oneDNN's bf16 convolutions)."""
    if device.type == "cuda":
        return True
    cpu = getattr(torch, "cpu", None)
    return device.type == "cpu" and any(getattr(cpu, probe, lambda: False)()
                                        for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"))


def precision_on(device: torch.device, wanted: str) -> str:
    """The precision used for ``wanted`` on ``device``: bf16 only where it is native, else fp32."""
    if wanted not in PRECISIONS:
        raise InputError(f"precision must be one of {list(PRECISIONS)}, got {wanted!r}")
    return "bf16" if wanted == "bf16" and native_bf16(device) else "fp32"


def autocast(device: torch.device, precision: str):
    """The context a model runs in at ``precision`` (as ``precision_on`` gave it)."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")
