"""Where a model runs and in what precision: one owner for device names, native bf16 and int8, and autocast.

The node, the trainer, the benchmarks, plan-demo and ``load_model`` all ask here,
so "cuda" on a machine without a GPU is refused with the same words everywhere,
and bf16 and int8 are taken only where the hardware multiplies them natively
(emulated, either is slower than fp32).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import torch

from vidpred_ros.errors import InputError
from vidpred_ros.model.int8 import has_vnni, quantize

if TYPE_CHECKING:
    from vidpred_ros.model.network import Predictor

PRECISIONS = ("fp32", "bf16", "int8")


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


def native_int8(device: torch.device) -> bool:
    """Whether int8 multiply-adds are native here: a CPU with VNNI (AVX-512 or AVX) or AMX, where oneDNN's
    int8 convolutions run at 3-4x its fp32 ones (docs/benchmarks.md). CUDA runs fp32 or bf16 instead."""
    return device.type == "cpu" and hasattr(torch.ops.onednn, "qconv2d_pointwise") and has_vnni()


def precision_on(device: torch.device, wanted: str) -> str:
    """The precision used for ``wanted`` on ``device``: bf16 and int8 only where they are native, else fp32."""
    if wanted not in PRECISIONS:
        raise InputError(f"precision must be one of {list(PRECISIONS)}, got {wanted!r}")
    native = {"fp32": True, "bf16": native_bf16(device), "int8": native_int8(device)}[wanted]
    return wanted if native else "fp32"


#: Why a precision was not taken, in the words every caller warns with.
MISSING = {"bf16": "has no native bf16 (a GPU, or a CPU with AMX or AVX-512 BF16)",
           "int8": "has no native int8 (a CPU with VNNI or AMX, and a PyTorch with oneDNN's int8 convolution)"}


def for_inference(model: Predictor, device: torch.device, wanted: str,
                  warn: Callable[[str], None]) -> tuple[Predictor, str]:
    """``model`` on ``device`` in eval mode, ready to run at ``wanted`` where it can (else fp32, saying why):
    its layout for that precision, and for int8 its convolutions quantized with the ranges its checkpoint
    was calibrated with (``vidpred calibrate-int8``). Returns the model and the precision it runs at."""
    precision = precision_on(device, wanted)
    if precision != wanted:
        warn(f"precision {wanted}: {device} {MISSING[wanted]}; running fp32")
    if precision == "int8" and model.int8_ranges is None:
        warn("precision int8: the checkpoint holds no int8 calibration (vidpred calibrate-int8 --checkpoint "
             "CKPT --data SHARDS adds it); running fp32")
        precision = "fp32"
    model = model.to(device).eval()
    if precision == "int8":
        return quantize(model, model.int8_ranges), precision
    return model.lay_out_for(precision), precision


def autocast(device: torch.device, precision: str):
    """The context a model runs in at ``precision`` (as ``precision_on`` gave it)."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")
