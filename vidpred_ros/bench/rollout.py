"""`vidpred bench`: planning-shaped rollouts against the machine's own dense-convolution speed (a 5x5
convolution of the model's heaviest ConvLSTM gate shape at the same batch, timed in the same process), and
optionally against the plain network and the public port of the 2016 code."""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import torch

from vidpred_ros.bench.timing import conv5x5_reference, interleaved, machine, matmul_gflops, timer
from vidpred_ros.errors import InputError
from vidpred_ros.model.config import ModelChoice, ModelConfig
from vidpred_ros.model.device import MISSING, autocast, native_int8, precision_on, resolve_device
from vidpred_ros.model.flops import ENCODER_LAYERS, macs_per_frame
from vidpred_ros.model.int8 import calibrate, quantize
from vidpred_ros.model.layers import memory_format
from vidpred_ros.model.network import build_model
from vidpred_ros.model.plain import PlainPredictor
from vidpred_ros.options import option
from vidpred_ros.resources import retain_freed_memory


@dataclass(frozen=True)
class BenchOptions(ModelChoice):
    """A planning-shaped rollout of fresh weights of ``model``/``preset``."""

    candidates: int = option(32, "candidate action sequences", low=1)
    horizon: int = option(10, "predicted steps per candidate", low=1)
    device: str = option("cpu", "torch device")
    warmup: int = option(1, "untimed runs first", low=0)
    repeats: int = option(3, "timed runs (the median is reported)", low=1)
    bf16: bool = option(False, "bf16 autocast where the device has native bf16 (any CUDA GPU; CPUs with AMX or "
                               "AVX-512 BF16); fp32 elsewhere, as the output's precision says")
    int8: bool = option(True, "also time the model with int8 convolutions where the CPU has VNNI or AMX, "
                              "interleaved (calibrated on the benchmark's own inputs: its accuracy on recorded "
                              "pushes is vidpred calibrate-int8 --test's)")
    independent: bool = option(True, "also time the same candidates with unshared contexts and as separate calls")
    baseline: bool = option(False, "also time a plain implementation of the same network (same weights), "
                                   "interleaved with the model, and print the speed-up and the largest difference")
    peer: str | None = option(None, "also time the public PyTorch port of the 2016 code, imported from this "
                                    "clone of github.com/Xiaohui9607/physical_interaction_video_prediction_pytorch "
                                    "(its networks.py), on the same inputs, interleaved; paper preset only")


@dataclass(frozen=True)
class RolloutInputs:
    """A context (K frames, states, K-1 actions) and N candidates' actions for T steps, on the device."""

    frames: torch.Tensor
    states: torch.Tensor
    context_actions: torch.Tensor
    actions: torch.Tensor

    @classmethod
    def random(cls, config: ModelConfig, candidates: int, horizon: int, device: torch.device) -> RolloutInputs:
        context, size = config.context_frames, config.image_size
        return cls(torch.rand(context, config.image_channels, size, size, device=device),
                   torch.randn(context, config.state_dim, device=device),
                   torch.randn(context - 1, config.action_dim, device=device),
                   torch.randn(candidates, horizon, config.action_dim, device=device))


def run_benchmark(options: BenchOptions, seed: int = 0) -> dict[str, Any]:
    """Time ``rollout`` of N candidates from one context.

    With ``independent`` it also times the same candidates with unshared
    contexts (one batched forward, every candidate warming up on its own copy)
    and as N separate one-candidate rollout calls.
    """
    o = options
    candidates, horizon = o.candidates, o.horizon
    dev = resolve_device(o.device)
    precision = precision_on(dev, "bf16" if o.bf16 else "fp32")
    retained = retain_freed_memory()  # as the predictor serves (process-wide: the references get it too)
    config = o.config()
    torch.manual_seed(seed)
    model = build_model(config).to(dev).eval().lay_out_for(precision)  # as served
    inputs = RolloutInputs.random(config, candidates, horizon, dev)
    mixed = autocast(dev, precision)

    def shared() -> torch.Tensor:
        with torch.inference_mode(), mixed:
            return model.rollout(inputs.frames, inputs.states, inputs.context_actions, inputs.actions,
                                 return_masks=False, return_transforms=False).frames

    macs = macs_per_frame(model)
    runs: dict[str, Callable[[], Any]] = {"rollout": shared}
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    if macs["total"]:
        s = config.lstm_sizes
        lstm7_in = s[6] + s[5] + (s[1] if config.skips else 0)
        runs["conv"], conv_flop, reference = conv5x5_reference(candidates, lstm7_in, 4 * s[6], config.image_size // 2,
                                                                dev, dtype, memory_format(model.enc0.weight))
    others, compared = _others(model, shared, inputs, mixed, dev, o.baseline, o.peer) \
        if o.baseline or o.peer else ({}, {})
    int8 = o.int8 and precision == "fp32" and bool(macs["total"]) and native_int8(dev)
    if int8:
        runs["int8"], int8_frames = _int8(model, inputs)
    times = interleaved(runs | others, dev, o.warmup, o.repeats)
    seconds = statistics.median(times["rollout"])
    encoder = sum(v for name, v in macs.items() if name.split(".")[0] in ENCODER_LAYERS)
    # What the shared rollout actually executes: K-1 context steps and the first
    # step's encoder at batch 1, everything else at batch N.
    executed = (config.context_frames - 1) * macs["total"] + encoder + candidates * (horizon * macs["total"] - encoder)
    result: dict[str, Any] = {
        "model": config.name, "preset": o.preset, "device": str(dev), "bf16": precision == "bf16", **machine(),
        "precision": "bf16 autocast" if precision == "bf16" else "fp32",
        "torch_threads": torch.get_num_threads(), "retained_freed_memory": retained,
        "candidates": candidates, "horizon": horizon,
        "warmup": o.warmup, "repeats": o.repeats,
        "rollout_median_s": seconds, "frames_per_s": candidates * horizon / seconds,
        "gmac_per_frame": macs["total"] / 1e9,
        "achieved_gflops": 2 * executed / seconds / 1e9 if macs["total"] else 0.0,
    }
    if macs["total"]:
        # Each repeat's rollout against the convolution timed right after it, so that a noisy
        # neighbour cannot move one without the other.
        ratios = [(2 * executed / rollout) / (conv_flop / conv)
                  for rollout, conv in zip(times["rollout"], times["conv"], strict=True)]
        result.update(reference, conv5x5_gflops=conv_flop / statistics.median(times["conv"]) / 1e9,
                      matmul_gflops=matmul_gflops(dev, dtype), ratio_to_conv5x5=statistics.median(ratios))
    result.update(compared, **_against_others(times, seconds, candidates * horizon))
    if int8:
        result.update(int8_median_s=statistics.median(times["int8"]),
                      int8_frames_per_s=candidates * horizon / statistics.median(times["int8"]),
                      int8_speedup=seconds / statistics.median(times["int8"]),
                      int8_psnr_vs_fp32_db=_psnr(int8_frames, shared()))
    elif o.int8 and precision == "fp32" and macs["total"]:
        result["int8"] = f"not timed: {dev} {MISSING['int8']}"
    if o.independent:
        result.update(_unshared(model, inputs, mixed, dev, o.warmup, o.repeats, seconds))
    return result


def _int8(model, inputs: RolloutInputs) -> tuple[Callable[[], torch.Tensor], torch.Tensor]:
    """The int8 model's rollout of the same inputs (calibrated on them), and its frames."""
    def rollout(network) -> torch.Tensor:
        with torch.inference_mode():
            return network.rollout(inputs.frames, inputs.states, inputs.context_actions, inputs.actions,
                                   return_masks=False, return_transforms=False).frames

    int8 = quantize(model, calibrate(model, rollout))
    return (lambda: rollout(int8)), rollout(int8)


def _psnr(frames: torch.Tensor, reference: torch.Tensor) -> float:
    mse = float((frames.float() - reference.float()).square().mean())
    return 10 * math.log10(1 / max(mse, 1e-12))


def _against_others(times: dict[str, list[float]], seconds: float, frames: int) -> dict[str, float]:
    """The plain implementation's and the port's medians, and the model's speed-up over each."""
    result: dict[str, float] = {}
    if "plain" in times:
        result["baseline_median_s"] = statistics.median(times["plain"])
        result["speedup_over_baseline"] = result["baseline_median_s"] / seconds
    if "peer" in times:
        result["peer_median_s"] = statistics.median(times["peer"])
        result["peer_frames_per_s"] = frames / result["peer_median_s"]
        result["speedup_over_peer"] = result["peer_median_s"] / seconds
        if "plain" in times:
            result["baseline_over_peer"] = result["peer_median_s"] / result["baseline_median_s"]
    return result


def _unshared(model, inputs: RolloutInputs, mixed, device: torch.device, warmup: int, repeats: int,
              seconds: float) -> dict[str, float]:
    """The same candidates without the shared context: one batched forward in which every candidate warms
    up on its own copy, and N separate one-candidate rollout calls."""
    candidates, horizon = inputs.actions.shape[:2]
    frames, states, context_actions, actions = inputs.frames, inputs.states, inputs.context_actions, inputs.actions

    def independent() -> None:
        seq_frames = torch.cat([frames[None].expand(candidates, -1, -1, -1, -1),
                                frames[-1:][None].expand(candidates, horizon, -1, -1, -1)], dim=1)
        seq_states = states[:1][None].expand(candidates, len(frames) + horizon, -1)
        seq_actions = torch.cat([context_actions[None].expand(candidates, -1, -1), actions], dim=1)
        with torch.inference_mode(), mixed:
            model(seq_frames, seq_states, seq_actions)

    def separate_calls() -> None:
        with torch.inference_mode(), mixed:
            for n in range(candidates):
                model.rollout(frames, states, context_actions, actions[n:n + 1],
                              return_masks=False, return_transforms=False)

    median_seconds = timer(device)
    unshared = median_seconds(independent, warmup, repeats)
    separate = median_seconds(separate_calls, 0, 1)
    return {"independent_median_s": unshared, "shared_speedup": unshared / seconds,
            "separate_calls_s": separate, "batched_speedup_over_separate_calls": separate / seconds}


def load_peer(folder: str | Path) -> type:
    """The port's ``network`` class, imported from the user's clone (never part of this package)."""
    import importlib.util

    path = Path(folder) / "networks.py"
    if not path.is_file():
        raise InputError(f"--peer {folder}: no networks.py there; clone "
                         f"https://github.com/Xiaohui9607/physical_interaction_video_prediction_pytorch and give "
                         f"its folder")
    spec = importlib.util.spec_from_file_location("vidpred_peer_networks", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.network


def _others(model, rollout: Callable[[], torch.Tensor], inputs: RolloutInputs, mixed, device,
            baseline: bool, peer: str | None) -> tuple[dict[str, Callable[[], Any]], dict[str, Any]]:
    """The plain implementation and the port as runs to time beside the model's ``rollout``, and the largest
    difference between its frames and the plain implementation's. The port has no shared context: each
    candidate runs the K context steps itself, as the plain implementation does."""
    frames, states, context_actions, actions = inputs.frames, inputs.states, inputs.context_actions, inputs.actions
    config, n = model.config, actions.shape[0]
    context, horizon = frames.shape[0], actions.shape[1]
    runs: dict[str, Callable[[], Any]] = {}
    out: dict[str, Any] = {}

    def inference(run: Callable[[], Any]) -> Callable[[], Any]:
        def under_autocast() -> Any:
            with torch.inference_mode(), mixed:
                return run()
        return under_autocast

    if baseline:
        plain = PlainPredictor(config).to(device).eval()
        plain.load_state_dict(model.state_dict())
        plain.to(memory_format=memory_format(model.enc0.weight))  # the layout PyTorch's guide advises
        seq_frames = frames[None].expand(n, -1, -1, -1, -1).contiguous()
        seq_actions = torch.cat([context_actions[None].expand(n, -1, -1), actions], dim=1)
        runs["plain"] = inference(lambda: plain(seq_frames, states[:1].expand(n, -1), seq_actions))
        out["baseline_max_abs_difference"] = float((rollout().float() - runs["plain"]().float()).abs().max())
    if peer:
        if config.preset != "paper" or config.kind not in ("cdna", "dna", "stp"):
            raise InputError(f"--peer times the port's paper-size cdna, dna or stp, not {config.name}/"
                             f"{config.preset}")
        network = load_peer(peer)(num_masks=config.num_transforms if config.kind != "dna" else 1,
                                  cdna=config.kind == "cdna", dna=config.kind == "dna",
                                  stp=config.kind == "stp", context_frames=context).to(device).eval()
        # Its inputs: K context frames, then one slot per predicted step (its own predictions fill them).
        images = [frames[i][None].expand(n, -1, -1, -1).contiguous() for i in range(context)]
        images += [images[-1]] * horizon
        steps = [context_actions[i][None].expand(n, -1) for i in range(context - 1)] + list(actions.unbind(1))
        start_state = states[:1].expand(n, -1).contiguous()
        runs["peer"] = inference(lambda: network(images, steps + [steps[-1]], start_state))
    return runs, out
