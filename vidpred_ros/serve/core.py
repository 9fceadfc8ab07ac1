"""The predictor core: validates a request, runs one chunked batched rollout, scores it, times it.

The context is encoded once; candidates are then imagined a chunk at a time and,
when the request carries a goal, scored as they come (``vidpred_ros.serve.costs``),
so a planner's request for hundreds of candidates keeps costs, not frames. A
stochastic model imagines ``num_samples`` futures of every candidate; a
candidate's cost is then the mean over its samples, or the mean of its worst
ones (``worst_fraction``: a risk-averse planner's choice).
Everything a ROS service answers comes from here, so it is tested without ROS.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from vidpred_ros.errors import InputError
from vidpred_ros.model.device import PRECISIONS, autocast, for_inference, resolve_device
from vidpred_ros.model.network import Prediction, Predictor
from vidpred_ros.options import check, option
from vidpred_ros.resources import retain_freed_memory
from vidpred_ros.robot.preprocess import to_model_input, unit_to_uint8
from vidpred_ros.robot.sync import bridge_option, tolerance_option
from vidpred_ros.robot.tracks import Window
from vidpred_ros.serve.budget import (
    LOAD_STEP,
    PROBE_IDLE_S,
    PROBE_RETRY_MAX_S,
    PROBE_RETRY_S,
    PROBE_STALE_S,
    PROBE_STEPS,
    WARM_UP_STEPS,
    RolloutCost,
)
from vidpred_ros.serve.context import Context
from vidpred_ros.serve.costs import Goal, over_samples, pixel_maps_at, score
from vidpred_ros.serve.fields import check_range, flag, integer, numbers
from vidpred_ros.topics import Topics


@dataclass
class PredictRequest:
    actions: np.ndarray               # flat float32, num_candidates * horizon * action_dim
    num_candidates: int
    horizon: int
    return_frames: bool = True
    return_masks: bool = False
    goal: Goal | None = None          # score the candidates against it
    return_step_costs: bool = False
    masks_uint8: bool = False         # masks as 0-255 (a quarter of the bytes of float32)
    num_samples: int = 1              # futures per candidate (a stochastic model's; a deterministic one has 1)
    worst_fraction: float = 1.0       # a candidate's cost: the mean of this fraction of its worst samples
    seed: int = 0                     # of the samples' latents: the same request, the same answer


@dataclass
class PredictResult:
    """Rows are candidate-major: with S samples (``samples``), rows n*S .. n*S+S-1 are candidate n's."""

    frames: np.ndarray | None         # (N*S, T, S, S, 3) uint8
    masks: np.ndarray | None          # (N*S, T, M, S, S) float32, or uint8 0-255 when asked
    states: np.ndarray                # (N*S, T, D) float32
    model_seconds: float
    costs: np.ndarray | None = None            # (N,) float32 over the samples, when a goal was given
    step_costs: np.ndarray | None = None       # (N, T) float32, the samples' mean, on request
    pixel_positions: np.ndarray | None = None  # (N*S, T, D, 2) expected (u, v) of the designated pixels
    sample_costs: np.ndarray | None = None     # (N, S) float32: each sample's cost, with a goal
    samples: int = 1


@dataclass(frozen=True)
class RuntimeOptions:
    """How rollouts run: shared by the node (``ServeOptions``), plan-demo and bench-plan."""

    device: str = option("cpu", "torch device, e.g. cpu or cuda")
    chunk_size: int = option(50, "candidates imagined at once: bounds memory; 50 is fastest for the shipped "
                                 "model on a 2-core CPU (fewer per-step overheads, activations still in cache), "
                                 "raise it on a GPU", low=1)
    torch_threads: int = option(0, "torch intra-op threads; 0 keeps PyTorch's default (one per core); the "
                                   "nodes and the vidpred command let idle threads sleep, so they share busy "
                                   "cores (docs/ros.md, Threads)", low=0)
    precision: str = option("fp32", "fp32; bf16 autocast where the device has native bf16 (GPUs; CPUs with AMX or "
                                    "AVX-512 BF16: 2-3x faster there, frames differ by ~1e-3); int8 convolutions "
                                    "where the CPU has VNNI or AMX and the checkpoint an int8 calibration "
                                    "(vidpred calibrate-int8); elsewhere fp32, with a warning",
                            choices=PRECISIONS)
    compile: bool = option(False, "torch.compile the model's step (a minute or more of compiling at the first "
                                  "request of each chunk shape; chunks are padded to one shape; eager if it fails)")

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class ServeOptions(RuntimeOptions):
    """How a model is served: the predictor node's parameters, declared from here."""

    model: str = option("", "checkpoint to serve: a .safetensors file or a shipped name "
                        "(cdna_small, cdna_sv2p_small); empty: cdna_small")
    robot: str = option("sim", "robot mapping (camera, state and action streams): a shipped name or a YAML file; "
                               "the model must have been trained on the same vector layout")
    max_candidate_steps: int = option(20_000, "largest num_candidates x num_samples x horizon a request may ask "
                                              "for", low=1)
    max_samples: int = option(1000, "most samples per candidate a request may ask for", low=1)
    context_max_age: float = option(1.0, "seconds an image may be old to form a context", above=0.0)
    camera_reliability: str = option("auto", "camera subscription: auto follows the publishers (reliable when "
                                             "they all offer it, else best effort; rechecked every second), or "
                                             "reliable / best_effort", choices=("auto", "reliable", "best_effort"))
    sync_tolerance: float = tolerance_option()
    sync_bridge: float = bridge_option()
    frame_id: str = option(Topics().camera_frame, "frame of published predictions")
    max_designated_pixels: int = option(64, "most designated pixels a goal may have", low=1)
    max_response_bytes: int = option(256 * 2**20, "largest answer (frames, masks, states, costs) in bytes",
                                     low=1024)
    max_work_bytes: int = option(2**30, "memory for one chunk's pixel maps as they move (three copies a "
                                        "step); chunks shrink to fit", low=2**20)
    max_input_deviation: float = option(100.0, "farthest a context state or an action may lie from the training "
                                               "data's mean, in its standard deviations; farther is refused",
                                        above=0.0)
    max_request_seconds: float = option(30.0, "time budget of one request: refused beforehand when the estimate "
                                              "(this request's shape, measured on this machine and following its "
                                              "load) says it would take longer, stopped between chunks when it "
                                              "does (the shipped model's 100 x 8 planning request takes 2-4 s on "
                                              "a busy 2-core CPU)", above=0.0)

    @property
    def window(self) -> Window:
        return Window(round(self.sync_tolerance * 1e9), round(self.sync_bridge * 1e9))

    @property
    def bridge_ns(self) -> int:
        return self.window.bridge_ns


class PredictorCore:
    """Validates requests and contexts, then runs chunked scored rollouts within bounded memory."""

    def __init__(self, model: Predictor, options: ServeOptions = ServeOptions(), warn=print):
        self.options, self.warn = options, warn
        self.device = resolve_device(options.device)
        if options.torch_threads:
            torch.set_num_threads(options.torch_threads)
        self.threads = torch.get_num_threads()
        if self.device.type == "cpu":
            retain_freed_memory()
        #: The precision actually used: emulated bf16 would be slower than fp32.
        self.model, self.precision = for_inference(model, self.device, options.precision, warn)
        self.cost = RolloutCost()  # calibrated by warm_up; until then nothing is refused for its time
        self.last_shape = (options.chunk_size, 0)   # (chunk width, designated pixels) of the last request
        self.last_work = float("-inf")              # time.monotonic() when a rollout last ended
        self.refused_for_time = float("-inf")       # ... when a request was last refused for its estimate
        self.retry_s = PROBE_RETRY_S
        self.probes = 0
        self.stopping = False
        self.compiled = options.compile and self.model.compile_steps()

    def _autocast(self):
        return autocast(self.device, self.precision)

    @property
    def config(self):
        return self.model.config

    def _mean_context(self) -> Context:
        """A context at the training data's mean state and actions, for the warm-up and the probes."""
        c = self.config
        context_frames, s = c.context_frames, c.image_size
        return Context(np.full((context_frames, s, s, 3), 128, np.uint8),
                       np.tile(np.float32(c.state_mean), (context_frames, 1)),
                       np.tile(np.float32(c.action_mean), (context_frames - 1, 1)), 0, 0.0, (s, s))

    def _mean_request(self, candidates: int, steps: int, pixels: int) -> PredictRequest:
        c = self.config
        goal = Goal(np.full((pixels, 2), (c.image_size - 1) / 2, np.float32),
                    np.zeros((pixels, 2), np.float32)) if pixels else None
        return PredictRequest(np.tile(np.float32(c.action_mean), candidates * steps), candidates, steps,
                              return_frames=False, goal=goal)

    def _timed(self, context: Context, request: PredictRequest) -> float:
        start = time.perf_counter()
        with self._autocast():
            self._predict(context, request, self.validate(request, budget=False), float("inf"), observe=False)
        return time.perf_counter() - start

    def warm_up(self) -> float:
        """Rollouts from the training data's mean state and actions, so that the first real request does not
        pay for lazy initialisation: they calibrate ``cost`` on chunks as wide as the served ones, and a model
        whose answer is not finite even there is refused."""
        width = self.options.chunk_size
        narrow, pixels = max(1, width // 4), min(4, self.options.max_designated_pixels)
        context = self._mean_context()
        start = time.perf_counter()
        try:
            try:
                self._timed(context, self._mean_request(width, 1, 0))
            except InputError:
                raise
            except Exception as error:  # a compiler that fails on this machine: serve eagerly
                if not self.compiled:
                    raise
                self.warn(f"torch.compile failed ({type(error).__name__}: {error}); serving eagerly")
                self.compiled = not self.model.compile_steps(False)
                self._timed(context, self._mean_request(width, 1, 0))
            encode = self._time_encoding(context)

            def steps_of(request: PredictRequest) -> float:
                # The request less its encoding; on a busy machine the encoding alone may have been held up
                # longer than the whole request, so never less than half the request.
                total = self._timed(context, request)
                return max(total - encode, total / 2)

            wide_s = steps_of(self._mean_request(width, WARM_UP_STEPS, 0))
            narrow_s = steps_of(self._mean_request(narrow, WARM_UP_STEPS, 0))
            pixel_width = min(width, self.chunk_size(pixels))
            pixels_s = steps_of(self._mean_request(pixel_width, WARM_UP_STEPS, pixels))
        except NotFinite as error:
            raise InputError(f"the model answers its own warm-up (the training data's mean state and actions) "
                             f"with {error}: refusing to serve it") from None
        # The pixel chunk may be narrower (max_work_bytes): compare it with a wide chunk of its own width.
        plain = RolloutCost.calibrated(encode, (width, wide_s), (narrow, narrow_s), (0, 0.0), WARM_UP_STEPS)
        self.cost = RolloutCost.calibrated(encode, (width, wide_s), (narrow, narrow_s),
                                           (pixels, wide_s + pixels_s - plain.chunk_seconds(pixel_width,
                                                                                            WARM_UP_STEPS, 0)),
                                           WARM_UP_STEPS)
        self.last_shape = (width, 0)
        return time.perf_counter() - start

    def _time_encoding(self, context: Context) -> float:
        start = time.perf_counter()
        with self._autocast():
            self.model.encode_context(torch.from_numpy(to_model_input(context.frames)).to(self.device),
                                      torch.from_numpy(context.states).to(self.device),
                                      torch.from_numpy(context.actions).to(self.device))
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        return time.perf_counter() - start

    def probe(self) -> float:
        """Re-measure the machine with one chunk of the last served (or refused) shape, its width and
        designated pixels; the load becomes what it says. Returns the seconds it took."""
        width, pixels = self.last_shape
        context = self._mean_context()
        request = self._mean_request(width, PROBE_STEPS, pixels)
        start = time.perf_counter()
        with self._autocast():
            self._predict(context, request, self.validate(request, budget=False), float("inf"), weight=1.0)
        self.probes += 1
        return time.perf_counter() - start

    def maintain(self, now: float | None = None) -> bool:
        """Call when idle: probes when the estimate may be stale, so that a node whose estimate refused
        requests re-measures a machine that got faster (after 2 s, backing off to 8 s while the refusals
        stay right), and any estimate is re-measured after a minute. True if it probed."""
        now = time.monotonic() if now is None else now
        if now - self.last_work < PROBE_IDLE_S:
            return False
        refused_since = self.refused_for_time > self.cost.updated
        due = self.cost.updated + (self.retry_s if refused_since else PROBE_STALE_S)
        if now < due:
            return False
        self.probe()
        if refused_since:
            self.retry_s = min(2 * self.retry_s, PROBE_RETRY_MAX_S)
        return True

    def estimate(self, request: PredictRequest, pixels: int | None = None) -> float:
        """Seconds the request would take on this machine now; InputError for a bad shape. ``pixels``: the
        designated pixels of a goal not yet placed in the model's image (else the request's goal's)."""
        n, t, pixels = self._shape(request, pixels)
        return self.cost.estimate(n * self.samples(request), t, pixels, self.chunk_size(pixels))

    def samples(self, request: PredictRequest) -> int:
        """The futures imagined per candidate: as asked of a stochastic model, one of a deterministic one."""
        asked = integer("num_samples", request.num_samples, 1, self.options.max_samples)
        return asked if self.config.stochastic else 1

    def _shape(self, request: PredictRequest, pixels: int | None = None) -> tuple[int, int, int]:
        limit = self.options.max_candidate_steps
        n = integer("num_candidates", request.num_candidates, 1, limit)
        t = integer("horizon", request.horizon, 1, limit)
        if pixels is None:
            goal = request.goal
            pixels = len(goal.designated_pixels) if isinstance(goal, Goal) and goal.uses_pixels else 0
        return n, t, pixels

    def response_bytes(self, request: PredictRequest, n: int, t: int) -> int:
        c = self.config
        masks = getattr(self.model, "num_masks", 0)
        candidates, n = n, n * self.samples(request)  # rows
        size = n * t * c.state_dim * 4
        size += n * t * c.image_size ** 2 * 3 if request.return_frames else 0
        size += n * t * masks * c.image_size ** 2 * (1 if request.masks_uint8 else 4) if request.return_masks else 0
        if request.goal is not None:
            designated = 0 if request.goal.designated_pixels is None else len(request.goal.designated_pixels)
            size += candidates * 4 + n * 4 + (candidates * t * 4 if request.return_step_costs else 0) \
                + n * t * designated * 8
        return size

    def validate(self, request: PredictRequest, budget: bool = True, pixels: int | None = None) -> np.ndarray:
        """The candidates as (N, T, A) float32, or InputError naming the field and value. Sizes, the answer's
        bytes and (``budget``) the time budget are checked before the actions are copied or converted;
        ``pixels`` as for ``estimate``."""
        if not isinstance(request, PredictRequest):
            raise InputError(f"a request must be a PredictRequest, got {type(request).__name__}")
        limit, c, options = self.options.max_candidate_steps, self.config, self.options
        n, t, pixels = self._shape(request, pixels)
        for name in ("return_frames", "return_masks", "return_step_costs", "masks_uint8"):
            flag(name, getattr(request, name))
        samples = self.samples(request)
        fraction = request.worst_fraction
        if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 < fraction <= 1:
            raise InputError(f"worst_fraction must be in (0, 1] (1: the mean over the samples), got {fraction!r}")
        integer("seed", request.seed, 0, 2**63 - 1)
        if n * samples * t > limit:
            raise InputError(f"num_candidates x num_samples x horizon = {n} x {samples} x {t} = {n * samples * t} "
                             f"exceeds the limit max_candidate_steps={limit}")
        goal = request.goal
        if goal is not None:
            if not isinstance(goal, Goal):
                raise InputError(f"goal must be a Goal, got {type(goal).__name__}")
            goal.validate(c.image_size, t, options.max_designated_pixels)
        size = self.response_bytes(request, n, t)
        if size > options.max_response_bytes:
            raise InputError(f"the answer would be {size / 2**20:.1f} MiB (frames, masks, states), over "
                             f"max_response_bytes={options.max_response_bytes / 2**20:.1f} MiB; ask for fewer "
                             f"candidates or steps, no frames, or masks_uint8")
        estimate = self.cost.estimate(n * samples, t, pixels, self.chunk_size(pixels))
        if budget and estimate > options.max_request_seconds:
            self.refused_for_time = time.monotonic()
            self.last_shape = (min(n * samples, self.chunk_size(pixels)), pixels)  # what an idle probe re-measures
            cost = self.cost
            per_step = cost.load * (cost.per_candidate_step + pixels * cost.per_pixel_step)
            raise OverBudget(f"the request would take ~{estimate:.1f} s on this machine now ({n * samples} x {t} "
                             f"candidate-steps at {per_step * 1e3:.2f} ms"
                             + (f" with {pixels} designated pixels" if pixels else "")
                             + f", measured {max(0.0, time.monotonic() - cost.updated):.0f} s ago), over "
                               f"max_request_seconds={options.max_request_seconds:g}; ask for fewer candidates, "
                               f"steps or pixels")
        # An array is counted as it is; anything else (lists, scalars) is converted first.
        actions = request.actions if isinstance(request.actions, np.ndarray) else \
            numbers("actions", request.actions, dtype=np.float32)
        if actions.size != n * t * c.action_dim:
            raise InputError(f"actions has {actions.size} values; num_candidates x horizon x action_dim "
                             f"= {n} x {t} x {c.action_dim} = {n * t * c.action_dim}")
        actions = numbers("actions", actions, dtype=np.float32).reshape(n, t, c.action_dim)
        check_range("actions", actions, c.action_mean, c.action_std, c.action_names, options.max_input_deviation)
        return actions

    def check_context(self, context: Context) -> None:
        c = self.config
        context_frames, s = c.context_frames, c.image_size
        if not isinstance(context, Context):
            raise InputError(f"a context must be a Context, got {type(context).__name__}")
        frames = context.frames
        if not isinstance(frames, np.ndarray) or frames.shape != (context_frames, s, s, 3) or frames.dtype != np.uint8:
            raise InputError(f"context frames must be ({context_frames}, {s}, {s}, 3) uint8, got "
                             f"{getattr(frames, 'shape', None)} {getattr(frames, 'dtype', type(frames).__name__)}")
        for name, value, shape, stats in (
                ("states", context.states, (context_frames, c.state_dim), (c.state_mean, c.state_std, c.state_names)),
                ("actions", context.actions, (context_frames - 1, c.action_dim),
                 (c.action_mean, c.action_std, c.action_names))):
            array = numbers(f"context {name}", value)
            if array.shape != shape:
                raise InputError(f"context {name} have shape {array.shape}, the model needs {shape}")
            check_range(f"context {name}", array, *stats, self.options.max_input_deviation)

    def chunk_size(self, designated: int) -> int:
        """Candidates per chunk: the option, fewer where the pixel maps would exceed max_work_bytes."""
        c = self.config
        if not designated:
            return self.options.chunk_size
        copies = 3  # the maps ride along with the frame's channels: concatenated, padded and moved each step
        per_candidate = copies * designated * c.image_size ** 2 * 4
        return max(1, min(self.options.chunk_size, self.options.max_work_bytes // per_candidate))

    def predict(self, context: Context, request: PredictRequest) -> PredictResult:
        actions = self.validate(request)
        self.check_context(context)
        with self._autocast():
            result = self._predict(context, request, actions, time.perf_counter() + self.options.max_request_seconds)
        self.retry_s = PROBE_RETRY_S  # the machine serves: the next refusal is re-measured soon again
        return result

    def _predict(self, context: Context, request: PredictRequest, actions: np.ndarray, deadline: float,
                 observe: bool = True, weight: float = LOAD_STEP) -> PredictResult:
        """The rollout, chunk by chunk, checked against the deadline (and ``stop``) after every step; each
        chunk's time updates the cost estimate (``observe``, by ``weight``), a chunk the deadline cut
        short too."""
        c, goal = self.config, request.goal
        device, model = self.device, self.model
        start = time.perf_counter()
        encoded = model.encode_context(torch.from_numpy(to_model_input(context.frames)).to(device),
                                       torch.from_numpy(np.asarray(context.states, np.float32)).to(device),
                                       torch.from_numpy(np.asarray(context.actions, np.float32)).to(device))
        maps = pixel_maps_at(goal.designated_pixels, c.image_size).to(device) if goal and goal.uses_pixels else None
        parts: dict[str, list[np.ndarray]] = {name: [] for name in PARTS}
        pixels = 0 if maps is None else len(maps)
        samples = self.samples(request)
        generator = torch.Generator().manual_seed(request.seed)
        rows, horizon = self.chunk_size(pixels), actions.shape[1]   # a chunk's rows: candidates x samples
        chunk_size = max(1, rows // samples)
        if observe:
            self.last_shape = (min(chunk_size, len(actions)) * samples, pixels)
        done = 0
        for chunk in torch.from_numpy(actions).to(device).split(chunk_size):
            count, chunk_start = len(chunk), time.perf_counter()
            if self.compiled and count < chunk_size:  # one shape for the compiled graph: pad, then drop
                chunk = torch.cat([chunk, chunk[-1:].expand(chunk_size - count, -1, -1)])
            last = done + count == len(actions)

            def after_step(t: int, last: bool = last) -> None:
                if self.stopping:
                    raise Stopping("the node is stopping")
                if time.perf_counter() > deadline and not (last and t == horizon - 1):
                    raise _PastDeadline(t + 1)

            try:
                prediction = model.imagine(encoded, chunk, return_masks=request.return_masks,
                                           return_transforms=False, pixel_maps=maps, after_step=after_step,
                                           samples=samples, generator=generator)
            except _PastDeadline as cut:
                if observe:
                    self.cost.observe(time.perf_counter() - chunk_start, len(chunk) * samples, cut.steps, pixels,
                                      weight)
                raise OverBudget(f"stopped after {time.perf_counter() - start:.1f} s, at step {cut.steps} of "
                                 f"{horizon} of candidates {done}-{done + count - 1} ({done} of {len(actions)} "
                                 f"imagined): over max_request_seconds={self.options.max_request_seconds:g} (this "
                                 f"machine is slower now than measured); ask for fewer candidates or steps") from None
            if len(chunk) != count:
                prediction = Prediction(*(None if v is None else v[:count * samples] for v in
                                          (getattr(prediction, f) for f in Prediction.FIELDS)),
                                        samples=prediction.samples)
            self._collect(prediction, request, parts, done)
            done += count
            self.last_work = time.monotonic()
            if observe:
                self.cost.observe(time.perf_counter() - chunk_start, len(chunk) * samples, horizon, pixels, weight)
        joined = {name: np.concatenate(values) if values else None for name, values in parts.items()}
        return PredictResult(model_seconds=time.perf_counter() - start, samples=samples, **joined)

    def _collect(self, prediction: Prediction, request: PredictRequest, parts: dict[str, list[np.ndarray]],
                 done: int) -> None:
        """A chunk's answer, checked finite, in the parts the request asked for."""
        for name in ("frames", "states", "masks"):
            finite(name, getattr(prediction, name), done)
        parts["states"].append(prediction.states.float().cpu().numpy())
        if request.return_frames:
            parts["frames"].append(unit_to_uint8(prediction.frames).permute(0, 1, 3, 4, 2).cpu().numpy())
        if request.return_masks and prediction.masks is not None:
            masks = prediction.masks.float()
            parts["masks"].append((unit_to_uint8(masks) if request.masks_uint8 else masks).cpu().numpy())
        if request.goal is not None:
            scored = score(prediction, request.goal)
            finite("costs", scored.costs, done)
            per_sample = scored.costs.float().view(-1, prediction.samples)
            parts["sample_costs"].append(per_sample.cpu().numpy())
            parts["costs"].append(over_samples(per_sample, request.worst_fraction).cpu().numpy())
            if request.return_step_costs:
                steps = scored.step_costs.float()
                parts["step_costs"].append(steps.view(-1, prediction.samples, steps.shape[-1]).mean(1).cpu().numpy())
            if scored.pixel_positions is not None:
                parts["pixel_positions"].append(scored.pixel_positions.float().cpu().numpy())

    def stop(self) -> None:
        """End the request or probe under way at its next step (a node that is shutting down)."""
        self.stopping = True


class _PastDeadline(Exception):
    """Raised between two steps of a chunk past its request's deadline, with the steps it finished."""

    def __init__(self, steps: int):
        super().__init__(steps)
        self.steps = steps


class Stopping(InputError):
    """The node is shutting down: the request under way ends."""


class OverBudget(InputError):
    """Refused, or stopped, for its time: over max_request_seconds on this machine now."""


class NotFinite(InputError):
    """The model's answer holds NaN or infinity: refused, never sent."""


def finite(name: str, values: torch.Tensor | None, offset: int) -> None:
    if values is not None and not bool(torch.isfinite(values).all()):
        candidate = offset + int(torch.nonzero(~torch.isfinite(values.reshape(len(values), -1)))[0, 0])
        raise NotFinite(f"non-finite {name} (candidate {candidate}): the model's answer is not a number there, "
                        f"so it is not sent")


PARTS = ("frames", "masks", "states", "costs", "step_costs", "pixel_positions", "sample_costs")
