"""The predictor core: validates a request, runs one chunked batched rollout, scores it, times it.

The context is encoded once; candidates are then imagined a chunk at a time and,
when the request carries a goal, scored as they come (``vidpred_ros.serve.costs``),
so a planner's request for hundreds of candidates keeps costs, not frames.
Everything a ROS service answers comes from here, so it is tested without ROS.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from vidpred_ros.data.preprocess import camera_to_model_pixels, crop_and_resize, to_model_input
from vidpred_ros.data.sync import bridge_option, tolerance_option
from vidpred_ros.data.tracks import Window
from vidpred_ros.errors import InputError
from vidpred_ros.model.network import Predictor
from vidpred_ros.options import check, option
from vidpred_ros.serve.context import Context
from vidpred_ros.serve.costs import Goal, pixel_maps_at, score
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


@dataclass
class PredictResult:
    frames: np.ndarray | None         # (N, T, S, S, 3) uint8
    masks: np.ndarray | None          # (N, T, M, S, S) float32
    states: np.ndarray                # (N, T, D) float32
    model_seconds: float
    costs: np.ndarray | None = None            # (N,) float32, when a goal was given
    step_costs: np.ndarray | None = None       # (N, T) float32, on request
    pixel_positions: np.ndarray | None = None  # (N, T, D, 2) expected (u, v) of the designated pixels


@dataclass(frozen=True)
class ServeOptions:
    """How a model is served: the predictor node's parameters, declared from here."""

    model: str = option("", "checkpoint (.safetensors) to serve; empty: the shipped model")
    robot: str = option("sim", "robot mapping (camera, state and action streams): a shipped name or a YAML file; "
                               "the model must have been trained on the same vector layout")
    device: str = option("cpu", "torch device, e.g. cpu or cuda")
    max_candidate_steps: int = option(20_000, "largest num_candidates x horizon a request may ask for", low=1)
    chunk_size: int = option(256, "candidates imagined at once (bounds memory; 64 is faster on a 2-core CPU)",
                             low=1)
    context_max_age: float = option(1.0, "seconds an image may be old to form a context", above=0.0)
    sync_tolerance: float = tolerance_option()
    sync_bridge: float = bridge_option()
    frame_id: str = option(Topics().camera_frame, "frame of published predictions")

    def __post_init__(self) -> None:
        check(self)

    @property
    def window(self) -> Window:
        return Window(round(self.sync_tolerance * 1e9), round(self.sync_bridge * 1e9))

    @property
    def bridge_ns(self) -> int:
        return self.window.bridge_ns


def camera_goal(designated_pixels: np.ndarray, goal_pixels: np.ndarray, goal_image: np.ndarray | None,
                step_weights: np.ndarray, camera_size: tuple[int, int], image_size: int,
                clip: bool = False) -> Goal | None:
    """A goal in camera terms (flat (u, v) pairs, a camera-sized RGB goal image) in the model's; None if empty.

    The model sees the camera's centre crop; ``clip`` moves designated pixels
    beside it onto its border (plan-demo's ground truth can fall just outside),
    otherwise the goal's validation refuses them.
    """
    for name, values in (("designated_pixels", designated_pixels), ("goal_pixels", goal_pixels)):
        if len(values) % 2:
            raise InputError(f"{name} has {len(values)} values; it must hold (u, v) pairs")
    pixels = len(designated_pixels) or len(goal_pixels)
    if not pixels and goal_image is None:
        if len(step_weights):
            raise InputError("step_weights were given without a goal (designated_pixels or goal_image)")
        return None
    width, height = camera_size

    def to_model(values: np.ndarray) -> np.ndarray | None:
        pairs = np.asarray(values, dtype=np.float64).reshape(-1, 2)
        return camera_to_model_pixels(pairs, width, height, image_size) if len(pairs) else None

    designated = to_model(designated_pixels) if pixels else None
    if clip and designated is not None:
        designated = np.clip(designated, 0, image_size - 1)
    return Goal(designated_pixels=designated,
                goal_pixels=to_model(goal_pixels) if pixels else None,
                goal_image=None if goal_image is None else crop_and_resize(goal_image, image_size),
                step_weights=np.asarray(step_weights, dtype=np.float32) if len(step_weights) else None)


class PredictorCore:
    def __init__(self, model: Predictor, options: ServeOptions = ServeOptions()):
        self.options = options
        self.model = model.to(options.device).eval()
        self.device = torch.device(options.device)

    @property
    def config(self):
        return self.model.config

    def warm_up(self) -> float:
        """One small rollout so the first real request does not pay for lazy initialisation."""
        c = self.config
        k, s = c.context_frames, c.image_size
        context = Context(np.zeros((k, s, s, 3), np.uint8), np.zeros((k, c.state_dim), np.float32),
                          np.zeros((k - 1, c.action_dim), np.float32), 0, 0.0, (s, s))
        start = time.perf_counter()
        self.predict(context, PredictRequest(np.zeros(2 * c.action_dim, np.float32), 2, 1))
        return time.perf_counter() - start

    def validate(self, request: PredictRequest) -> np.ndarray:
        """The candidates as (N, T, A) float32, or InputError naming the field and value."""
        n, t, a = request.num_candidates, request.horizon, self.config.action_dim
        if n <= 0 or t <= 0:
            raise InputError(f"num_candidates and horizon must be positive, got {n} and {t}")
        if n * t > self.options.max_candidate_steps:
            raise InputError(f"num_candidates x horizon = {n} x {t} = {n * t} exceeds the limit "
                             f"max_candidate_steps={self.options.max_candidate_steps}")
        actions = np.asarray(request.actions, dtype=np.float32).reshape(-1)
        if actions.size != n * t * a:
            raise InputError(f"actions has {actions.size} values; num_candidates x horizon x action_dim = "
                             f"{n} x {t} x {a} = {n * t * a}")
        if not np.all(np.isfinite(actions)):
            bad = int(np.flatnonzero(~np.isfinite(actions))[0])
            raise InputError(f"actions[{bad}] is {actions[bad]}: every action must be finite")
        return actions.reshape(n, t, a)

    def predict(self, context: Context, request: PredictRequest) -> PredictResult:
        actions = self.validate(request)
        c, goal = self.config, request.goal
        if context.actions.shape != (c.context_frames - 1, c.action_dim):
            raise InputError(f"context actions have shape {context.actions.shape}, the model needs "
                             f"({c.context_frames - 1}, {c.action_dim})")
        if goal is not None:
            goal.validate(c.image_size, request.horizon)
        device, model = self.device, self.model
        start = time.perf_counter()
        encoded = model.encode_context(torch.from_numpy(to_model_input(context.frames)).to(device),
                                       torch.from_numpy(context.states).to(device),
                                       torch.from_numpy(context.actions).to(device))
        maps = pixel_maps_at(goal.designated_pixels, c.image_size).to(device) if goal and goal.uses_pixels else None
        parts: dict[str, list[np.ndarray]] = {name: [] for name in PARTS}
        for chunk in torch.from_numpy(actions).to(device).split(self.options.chunk_size):
            prediction = model.imagine(encoded, chunk, return_masks=request.return_masks, return_transforms=False,
                                       pixel_maps=maps)
            parts["states"].append(prediction.states.float().cpu().numpy())
            if request.return_frames:
                frames = (prediction.frames.clamp(0, 1) * 255 + 0.5).to(torch.uint8).permute(0, 1, 3, 4, 2)
                parts["frames"].append(frames.cpu().numpy())
            if request.return_masks and prediction.masks is not None:
                parts["masks"].append(prediction.masks.float().cpu().numpy())
            if goal is not None:
                scored = score(prediction, goal)
                parts["costs"].append(scored.costs.float().cpu().numpy())
                if request.return_step_costs:
                    parts["step_costs"].append(scored.step_costs.float().cpu().numpy())
                if scored.pixel_positions is not None:
                    parts["pixel_positions"].append(scored.pixel_positions.float().cpu().numpy())
        joined = {name: np.concatenate(values) if values else None for name, values in parts.items()}
        return PredictResult(model_seconds=time.perf_counter() - start, **joined)


PARTS = ("frames", "masks", "states", "costs", "step_costs", "pixel_positions")
