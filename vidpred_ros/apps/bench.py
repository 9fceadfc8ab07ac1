"""The benchmark verbs: speed targets are judged by the figures these print (JSON), never by timed tests.

* ``vidpred bench``: planning-shaped rollouts against the machine's own dense-conv
  speed, a 5x5 convolution of the model's heaviest ConvLSTM gate shape at the
  same batch, timed in the same process;
* ``vidpred bench-plan``: seconds per CEM replanning step, scored like the node's service;
* ``vidpred bench-loader``: samples/s of the training data loader.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vidpred_ros import assets
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.model.config import PRESETS, ModelChoice
from vidpred_ros.model.flops import ENCODER_LAYERS, macs_per_frame
from vidpred_ros.model.layers import memory_format, upsample
from vidpred_ros.model.network import build_model, inference_layout, native_bf16
from vidpred_ros.options import check, option
from vidpred_ros.serve.core import RuntimeOptions, retain_freed_memory


def _seconds(run: Callable[[], Any], device: torch.device) -> float:
    """One timed run; on a GPU the queued work is waited for on both sides."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    start = time.perf_counter()
    run()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter() - start


def _timer(device: torch.device) -> Callable[[Callable[[], Any], int, int], float]:
    def median_seconds(run: Callable[[], Any], warmup: int, repeats: int) -> float:
        for _ in range(warmup):
            run()
        return statistics.median([_seconds(run, device) for _ in range(repeats)])
    return median_seconds


def _interleaved(runs: dict[str, Callable[[], Any]], device: torch.device, warmup: int,
                 repeats: int) -> dict[str, list[float]]:
    """Seconds of each run, timed in turn repeat by repeat: the machine's noise hits all of them alike."""
    for _ in range(warmup):
        for run in runs.values():
            run()
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            times[name].append(_seconds(run, device))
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
    return 2 * n ** 3 / _timer(device)(lambda: a @ a, 2, 5) / 1e9


class _PlainLSTM(nn.Module):
    def __init__(self, inputs: int, channels: int):
        super().__init__()
        self.gates = nn.Conv2d(inputs + channels, 4 * channels, 5, padding=2)

    def forward(self, x, state):
        channels = self.gates.out_channels // 4
        h, c = state if state is not None else (x.new_zeros(x.shape[0], channels, *x.shape[2:]),) * 2
        i, j, f, o = torch.split(self.gates(torch.cat([x, h], 1)), channels, 1)
        c = c * torch.sigmoid(f + 1.0) + torch.sigmoid(i) * torch.tanh(j)
        h = torch.tanh(c) * torch.sigmoid(o)
        return h, (h, c)


class PlainPredictor(nn.Module):
    """The same network written the straightforward way: standard modules, one loop over every step of
    every candidate's whole sequence (context included), no sharing; upsampling and CDNA each one standard
    op, as the public port of the 2016 code does them. ``vidpred bench --baseline`` times it beside the
    model, in the model's memory layout (channels last for fp32 on a CPU, as PyTorch's performance guide
    advises for convolutions: one line any user would write); parameter names match, so it loads the
    model's weights."""

    def __init__(self, config):
        super().__init__()
        if not config.is_advection or config.drop_last_transform:
            raise InputError(f"the baseline covers cdna, dna and stp (not {config.name})")
        self.config = config
        s, up = config.lstm_sizes, config.upsample
        norm = lambda c: nn.GroupNorm(1, c, eps=1e-12)  # noqa: E731
        deconv = lambda c, bias=True: upsample(c, up, bias)  # noqa: E731  (each one standard transposed conv)
        self.enc0, self.enc0_norm = nn.Conv2d(3, s[0], 5, 2, 2, bias=False), norm(s[0])
        self.lstm1, self.norm1 = _PlainLSTM(s[0], s[0]), norm(s[0])
        self.lstm2, self.norm2 = _PlainLSTM(s[0], s[1]), norm(s[1])
        self.enc1 = nn.Conv2d(s[1], s[1], 3, 2, 1)
        self.lstm3, self.norm3 = _PlainLSTM(s[1], s[2]), norm(s[2])
        self.lstm4, self.norm4 = _PlainLSTM(s[2], s[3]), norm(s[3])
        self.enc2 = nn.Conv2d(s[3], s[3], 3, 2, 1)
        robot = config.state_dim + config.action_dim if config.use_state else 0
        self.enc3 = nn.Conv2d(s[3] + robot, s[3], 1)
        self.lstm5, self.norm5 = _PlainLSTM(s[3], s[4]), norm(s[4])
        self.enc4 = deconv(s[4])
        self.lstm6, self.norm6 = _PlainLSTM(s[4], s[5]), norm(s[5])
        c6 = s[5] + (s[1] if config.skips else 0)
        self.enc5 = deconv(c6)
        self.lstm7, self.norm7 = _PlainLSTM(c6, s[6]), norm(s[6])
        c7 = s[6] + (s[0] if config.skips else 0)
        self.enc6, self.enc6_norm = deconv(c7, False), norm(c7)
        generated = 3 if config.generate_pixels else 0
        kernels = 25 if config.kind == "dna" else 0
        self.enc7 = nn.Conv2d(c7, generated + kernels, 1) if generated + kernels else None
        self.state_pred = nn.Linear(config.state_dim + config.action_dim, config.state_dim)
        flat = s[4] * (config.image_size // 8) ** 2
        transformed = 1 if config.kind == "dna" else config.num_transforms
        if config.kind == "cdna":
            self.cdna_kernels = nn.Linear(flat, config.num_transforms * 25)
        if config.kind == "stp":
            self.stp_hidden = nn.Linear(flat, config.stp_hidden)
            self.stp_affine = nn.Linear(config.stp_hidden, config.num_transforms * 6)
        self.mask_logits = nn.Conv2d(c7, 1 + (1 if generated else 0) + transformed, 1)
        for name in ("state_mean", "state_std", "action_mean", "action_std"):
            self.register_buffer(name, torch.tensor(getattr(config, name)), persistent=False)

    @staticmethod
    def _kernels(logits, dim):
        positive = torch.relu(logits - 1e-12) + 1e-12
        return positive / positive.sum(dim=dim, keepdim=True)

    def step(self, image, state, action, lstm):
        c = self.config
        x = torch.relu(self.enc0_norm(self.enc0(image)))
        h1, lstm[0] = self.lstm1(x, lstm[0])
        h2, lstm[1] = self.lstm2(self.norm1(h1), lstm[1])
        e1 = torch.relu(self.enc1(self.norm2(h2)))
        h3, lstm[2] = self.lstm3(e1, lstm[2])
        h4, lstm[3] = self.lstm4(self.norm3(h3), lstm[3])
        e2 = torch.relu(self.enc2(self.norm4(h4)))
        robot = torch.cat([action, state], 1)
        if c.use_state:
            e2 = torch.cat([e2, robot[:, :, None, None].repeat(1, 1, *e2.shape[2:])], 1)
        h5, lstm[4] = self.lstm5(torch.relu(self.enc3(e2)), lstm[4])
        h5 = self.norm5(h5)
        h6, lstm[5] = self.lstm6(torch.relu(self.enc4(h5)), lstm[5])
        h6 = self.norm6(h6)
        h6 = torch.cat([h6, e1], 1) if c.skips else h6
        h7, lstm[6] = self.lstm7(torch.relu(self.enc5(h6)), lstm[6])
        h7 = self.norm7(h7)
        h7 = torch.cat([h7, x], 1) if c.skips else h7
        e6 = self.enc6_norm(self.enc6(h7))
        e7 = self.enc7(e6) if self.enc7 is not None else None
        gen = 3 if c.generate_pixels else 0
        n, _, height, width = image.shape
        if c.kind == "dna":  # the paper's eq. 1: weight (k, l) takes I(x - k, y - l)
            kernel = self._kernels(e7[:, gen:], 1)
            patches = nn.functional.unfold(image, 5, padding=2).view(n, 3, 25, height, width)
            warped = [(patches * kernel.flip(1)[:, None]).sum(2)]
        elif c.kind == "cdna":  # each sample's K kernels as a grouped convolution, colours as the batch
            kernels = self._kernels(self.cdna_kernels(h5.flatten(1)).view(n, -1, 5, 5), (2, 3))
            count = kernels.shape[1]
            out = nn.functional.conv2d(image.transpose(0, 1), kernels.flip(-1, -2).reshape(n * count, 1, 5, 5),
                                       padding=2, groups=n)
            warped = list(out.view(3, n, count, height, width).permute(1, 2, 0, 3, 4).unbind(1))
        else:
            theta = self.stp_affine(torch.relu(self.stp_hidden(h5.flatten(1)))).view(-1, 2, 3)
            count = theta.shape[0] // n
            grid = nn.functional.affine_grid(theta, [n * count, 3, height, width], align_corners=True)
            out = nn.functional.grid_sample(image.repeat_interleave(count, 0), grid, padding_mode="border",
                                            align_corners=True)
            warped = list(out.view(n, count, 3, height, width).unbind(1))
        images = [image] + ([torch.sigmoid(e7[:, :gen])] if gen else []) + warped
        masks = torch.softmax(self.mask_logits(e6), 1)
        prediction = sum(m[:, None] * im for m, im in zip(masks.unbind(1), images))
        return prediction, self.state_pred(robot)

    def forward(self, frames, states, actions):
        """frames (N, K, C, H, W) of context, states (N, S) at the first frame, actions (N, K-1+T, A):
        the T predicted frames (N, T, C, H, W)."""
        k = frames.shape[1]
        lstm = [None] * 7
        state = (states - self.state_mean) / self.state_std
        actions = (actions - self.action_mean) / self.action_std
        image, out = frames[:, 0], []
        for t in range(actions.shape[1]):
            image = frames[:, t] if t < k else image
            image, state = self.step(image, state, actions[:, t], lstm)
            if t >= k - 1:
                out.append(image)
        return torch.stack(out, 1)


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
    independent: bool = option(True, "also time the same candidates with unshared contexts and as separate calls")
    baseline: bool = option(False, "also time a plain implementation of the same network (same weights), "
                                   "interleaved with the model, and print the speed-up and the largest difference")
    peer: str | None = option(None, "also time the public PyTorch port of the 2016 code, imported from this "
                                    "clone of github.com/Xiaohui9607/physical_interaction_video_prediction_pytorch "
                                    "(its networks.py), on the same inputs, interleaved; paper preset only")


def run_benchmark(options: BenchOptions, seed: int = 0) -> dict[str, Any]:
    """Time ``rollout`` of N candidates from one context.

    With ``independent`` it also times the same candidates with unshared
    contexts (one batched forward, every candidate warming up on its own copy)
    and as N separate one-candidate rollout calls.
    """
    o = options
    candidates, horizon, warmup, repeats = o.candidates, o.horizon, o.warmup, o.repeats
    dev = torch.device(o.device)
    bf16 = o.bf16 and native_bf16(dev)
    retained = retain_freed_memory()  # as the predictor serves (process-wide: the references get it too)
    config = o.config()
    torch.manual_seed(seed)
    model = inference_layout(build_model(config).to(dev).eval(), dev, "bf16" if bf16 else "fp32")  # as served
    k, size = config.context_frames, config.image_size
    frames = torch.rand(k, config.image_channels, size, size, device=dev)
    states = torch.randn(k, config.state_dim, device=dev)
    context_actions = torch.randn(k - 1, config.action_dim, device=dev)
    actions = torch.randn(candidates, horizon, config.action_dim, device=dev)
    autocast = (torch.autocast(device_type=dev.type, dtype=torch.bfloat16) if bf16
                else contextlib.nullcontext())
    timer = _timer(dev)

    def shared() -> torch.Tensor:
        with torch.inference_mode(), autocast:
            return model.rollout(frames, states, context_actions, actions, return_masks=False,
                                 return_transforms=False).frames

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

    macs = macs_per_frame(model)
    runs: dict[str, Callable[[], Any]] = {"rollout": shared}
    if macs["total"]:
        s = config.lstm_sizes
        lstm7_in = s[6] + s[5] + (s[1] if config.skips else 0)
        dtype = torch.bfloat16 if bf16 else torch.float32
        runs["conv"], conv_flop, reference = conv5x5_reference(candidates, lstm7_in, 4 * s[6], size // 2, dev, dtype,
                                                                memory_format(model.enc0.weight))
    others, compared = _others(model, shared, frames, states, context_actions, actions, autocast, dev, o.baseline,
                               o.peer) if o.baseline or o.peer else ({}, {})
    times = _interleaved(runs | others, dev, warmup, repeats)
    seconds = statistics.median(times["rollout"])
    encoder = sum(v for name, v in macs.items() if name.split(".")[0] in ENCODER_LAYERS)
    # What the shared rollout actually executes: K-1 context steps and the first
    # step's encoder at batch 1, everything else at batch N.
    executed = (k - 1) * macs["total"] + encoder + candidates * (horizon * macs["total"] - encoder)
    frames_per_s = candidates * horizon / seconds
    result: dict[str, Any] = {
        "model": config.name, "preset": o.preset, "device": str(dev), "bf16": bf16, **machine(),
        "precision": "bf16 autocast" if bf16 else "fp32",
        "torch_threads": torch.get_num_threads(), "retained_freed_memory": retained,
        "candidates": candidates, "horizon": horizon,
        "warmup": warmup, "repeats": repeats,
        "rollout_median_s": seconds, "frames_per_s": frames_per_s,
        "gmac_per_frame": macs["total"] / 1e9,
        "achieved_gflops": 2 * executed / seconds / 1e9 if macs["total"] else 0.0,
    }
    if macs["total"]:
        # Each repeat's rollout against the convolution timed right after it, so that a noisy
        # neighbour cannot move one without the other.
        ratios = [(2 * executed / rollout) / (conv_flop / conv)
                  for rollout, conv in zip(times["rollout"], times["conv"])]
        result.update(reference, conv5x5_gflops=conv_flop / statistics.median(times["conv"]) / 1e9,
                      matmul_gflops=matmul_gflops(dev, dtype), ratio_to_conv5x5=statistics.median(ratios))
    result.update(compared)
    if "plain" in times:
        result["baseline_median_s"] = statistics.median(times["plain"])
        result["speedup_over_baseline"] = result["baseline_median_s"] / seconds
    if "peer" in times:
        result["peer_median_s"] = statistics.median(times["peer"])
        result["peer_frames_per_s"] = candidates * horizon / result["peer_median_s"]
        result["speedup_over_peer"] = result["peer_median_s"] / seconds
        if "plain" in times:
            result["baseline_over_peer"] = result["peer_median_s"] / result["baseline_median_s"]
    if o.independent:
        unshared = timer(independent, warmup, repeats)
        result["independent_median_s"] = unshared
        result["shared_speedup"] = unshared / seconds
        separate = timer(separate_calls, 0, 1)
        result["separate_calls_s"] = separate
        result["batched_speedup_over_separate_calls"] = separate / seconds
    return result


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


def _others(model, rollout: Callable[[], torch.Tensor], frames, states, context_actions, actions, autocast, device,
            baseline: bool, peer: str | None) -> tuple[dict[str, Callable[[], Any]], dict[str, Any]]:
    """The plain implementation and the port as runs to time beside the model's ``rollout``, and the largest
    difference between its frames and the plain implementation's. The port has no shared context: each
    candidate runs the K context steps itself, as the plain implementation does."""
    config, n = model.config, actions.shape[0]
    k, horizon = frames.shape[0], actions.shape[1]
    runs: dict[str, Callable[[], Any]] = {}
    out: dict[str, Any] = {}

    def inference(run: Callable[[], Any]) -> Callable[[], Any]:
        def under_autocast() -> Any:
            with torch.inference_mode(), autocast:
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
                                  stp=config.kind == "stp", context_frames=k).to(device).eval()
        # Its inputs: K context frames, then one slot per predicted step (its own predictions fill them).
        images = [frames[i][None].expand(n, -1, -1, -1).contiguous() for i in range(k)]
        images += [images[-1]] * horizon
        steps = [context_actions[i][None].expand(n, -1) for i in range(k - 1)] + list(actions.unbind(1))
        start_state = states[:1].expand(n, -1).contiguous()
        runs["peer"] = inference(lambda: network(images, steps + [steps[-1]], start_state))
    return runs, out


@dataclass(frozen=True)
class PlanBenchOptions(RuntimeOptions):
    checkpoint: str | None = option(None, "model (default: the shipped one)")
    model: str = option("cdna", "with --preset: time fresh weights of this model")
    preset: str | None = option(None, "time a fresh model of this preset instead of a checkpoint",
                                choices=tuple(sorted(PRESETS)))
    samples: tuple[int, ...] = option((100, 200, 400), "CEM samples per iteration, comma-separated", low=1)
    plans: tuple[str, ...] = option(("4x2", "5x3"), "distinct actions x action repeat, comma-separated")
    iterations: int = option(3, "CEM iterations", low=1)
    repeats: int = option(3, "timed replans per setting (the median is reported)", low=1)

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
    from vidpred_ros.apps.plan_demo import planning_scene
    from vidpred_ros.plan.mpc import PlannerOptions, VisualMPC
    from vidpred_ros.serve.core import PredictorCore, PredictRequest, ServeOptions
    from vidpred_ros.typed_json import dump

    o = options
    shapes = o.plan_shapes()
    model = build_model(ModelChoice(o.model, o.preset).config()) if o.preset else \
        load_model(assets.model_path(o.checkpoint))
    config = model.config
    runtime = {f.name: getattr(o, f.name) for f in dataclasses.fields(RuntimeOptions)}
    core = PredictorCore(model, ServeOptions(**runtime, max_candidate_steps=10**8, max_request_seconds=1e9))
    core.warm_up()
    scene = planning_scene(core)
    moves, commanded, score, context = scene.moves, scene.commanded, scene.score, scene.context
    rows = []
    for count in o.samples:
        for distinct, repeat in shapes:
            planner = PlannerOptions(samples=count, iterations=o.iterations, elites=min(10, count),
                                     distinct_actions=distinct, action_repeat=repeat, execute_steps=1)
            mpc = VisualMPC(moves, planner)
            horizon = distinct * repeat
            # The reference, timed in turn with the planner: the bare rollout of the same N x T, no scoring.
            bare = PredictRequest(np.tile(np.float32(config.action_mean), count * horizon), count, horizon,
                                  return_frames=False)
            mpc.plan(commanded, score)  # warm-up at this batch size
            core.predict(context, bare)
            plans, rollouts = [], []
            for _ in range(o.repeats):
                plans.append(mpc.plan(commanded, score).seconds)
                rollouts.append(core.predict(context, bare).model_seconds)
            seconds, rollout = float(np.median(plans)), float(np.median(rollouts))
            frames = count * o.iterations * horizon
            rows.append({"samples": count, "iterations": o.iterations, "distinct_actions": distinct,
                         "action_repeat": repeat, "horizon": horizon, "seconds_per_replan": seconds,
                         "predicted_frames_per_replan": frames, "predicted_frames_per_s": frames / seconds,
                         "bare_rollout_frames_per_s": count * horizon / rollout,
                         "fraction_of_bare_rollout": (frames / seconds) / (count * horizon / rollout)})
    return {"model": f"{config.name}/{config.preset}", "threads": torch.get_num_threads(), **dump(runtime),
            "precision_used": core.precision, "compiled": core.compiled, **machine(), "results": rows}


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


@dataclass(frozen=True)
class TrainBenchOptions:
    config: str = option("cdna-small-cpu", "training settings: a shipped name or a YAML file")
    iterations: int = option(8, "timed iterations per measurement (after two untimed)", low=1)

    def __post_init__(self) -> None:
        check(self)


def benchmark_training(data: str | Path, options: TrainBenchOptions = TrainBenchOptions(),
                       overrides: list[str] = (), progress: bool = False) -> dict[str, Any]:
    """The trainer's samples/s against pure forward + backward + Adam steps on one fixed batch, with the
    shards lazy (read from disk, ``workers`` threads ahead) and in memory: what feeding the model costs."""
    import tempfile

    from vidpred_ros.train.config import TrainConfig
    from vidpred_ros.train.loop import (
        model_config_for,
        native_bf16,
        resolve_device,
        sequence_loss,
        train,
    )

    base = TrainConfig.load(options.config, [*overrides, f"data={data}"])
    n = options.iterations
    rows = {}
    for in_memory in (False, True):
        config = TrainConfig.from_dict({**base.to_dict(), "in_memory": in_memory, "iterations": n + 2,
                                        "val_every": 10**9, "checkpoint_every": 10**9, "image_every": 10**9,
                                        "log_every": 10**9})
        with tempfile.TemporaryDirectory() as folder:
            config = TrainConfig.from_dict({**config.to_dict(), "out": str(Path(folder) / "run")})
            if progress:
                print(f"bench-train: the trainer, shards {'in memory' if in_memory else 'lazy'} "
                      f"({n} timed iterations)", file=sys.stderr, flush=True)
            warm = train(TrainConfig.from_dict({**config.to_dict(), "iterations": 2}), progress=False)
            timed = train(config, resume=True, progress=progress)
        device = resolve_device(config.device)
        dataset = ShardDataset(data, config.sequence_length, "train", config.val_fraction, config.seed,
                               in_memory=True, device=device)
        torch.manual_seed(config.seed)
        model = build_model(model_config_for(config, dataset)).to(device).train()
        optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
        batch = dataset.batch(torch.arange(config.batch_size) % len(dataset))
        autocast = torch.autocast(device.type, dtype=torch.bfloat16) if config.bf16 and native_bf16(device) \
            else contextlib.nullcontext()

        def step() -> None:
            with autocast:
                out = model(batch["frames"], batch["states"], batch["actions"], num_ground_truth=config.batch_size // 2,
                            generator=torch.Generator().manual_seed(0))
            loss = sequence_loss(out, batch["frames"], batch["states"], config.context_frames,
                                 config.state_loss_weight)[0]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

        if progress:
            print(f"bench-train: pure forward + backward + Adam on one batch ({n} iterations)", file=sys.stderr,
                  flush=True)
        pure = _timer(device)(step, 2, n) * n  # the median step, times n
        pure_rate = n * config.batch_size / pure
        rows["in_memory" if in_memory else "lazy"] = {
            "trainer_samples_per_s": timed.samples_per_s, "pure_samples_per_s": pure_rate,
            "fraction_of_pure": timed.samples_per_s / pure_rate, "workers": 0 if in_memory else config.workers,
            "warm_up_s": warm.seconds}
    return {"data": str(data), "config": options.config, "model": f"{base.model}/{base.preset}",
            "batch_size": base.batch_size, "iterations": n, "threads": torch.get_num_threads(), "results": rows}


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
    from vidpred_ros.data.vectors import POSE_FIELDS
    from vidpred_ros.serve.core import torch_device
    o = options
    device = torch_device(o.device)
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
                                      [f"preset={o.preset}", f"batch_size={o.batch_size}", f"device={o.device}",
                                       f"bf16={str(bf16).lower()}", "val_fraction=0.1"])
    return {"device": str(device), **machine(), "model": f"{o.model}/{o.preset}", "bf16": bf16,
            "rollout": [{k: r[k] for k in ("candidates", "horizon", "frames_per_s", "achieved_gflops",
                                           "conv5x5_gflops", "ratio_to_conv5x5")} for r in rollouts],
            "cem_step": planning["results"][0], "training": training}
