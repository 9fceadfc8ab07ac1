"""Costs of imagined futures for visual MPC (docs/planning.md), scored where the rollout runs.

Designated-pixel cost: probability maps that start at the designated pixels are
moved by the model's own masks and transforms like the image
(``Predictor.imagine(pixel_maps=...)``, where the generated-pixel channel carries
no mass); a step's cost is the expected Euclidean distance of each renormalised
map to its goal pixel, summed over the designated pixels. Goal-image cost: the
mean squared error of a predicted frame to a goal image. Steps are weighted:
by default every step 1 and the last ``FINAL_WEIGHT`` for designated pixels, the
last step alone for a goal image. A stochastic model's samples of a candidate
are scored one by one and joined by ``over_samples``: their mean, or the mean of
the worst of them (the conditional value at risk of the cost).

Pixels are (u, v) = (column, row) in the model's S x S image, pixel centres at
integers; ``vidpred_ros.robot.preprocess`` maps camera pixels to these.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from vidpred_ros.errors import InputError
from vidpred_ros.model.network import Prediction
from vidpred_ros.robot.preprocess import to_model_input

FINAL_WEIGHT = 10.0
#: The largest step weight: a step's cost (at most a few thousand squared pixels, or a mean squared
#: error under 1) times it stays far inside float32, so a weighted sum cannot overflow to infinity.
MAX_STEP_WEIGHT = 1e6


@dataclass(frozen=True)
class Goal:
    """What a planner wants: designated pixels and their goals, or a goal image."""

    designated_pixels: np.ndarray | None = None   # (D, 2) u, v
    goal_pixels: np.ndarray | None = None         # (D, 2) u, v
    goal_image: np.ndarray | None = None          # (S, S, 3) uint8, already cropped and resized
    step_weights: np.ndarray | None = None        # (T,); None: the cost's default

    @property
    def uses_pixels(self) -> bool:
        return self.designated_pixels is not None

    def validate(self, image_size: int, horizon: int, max_pixels: int = 64) -> None:
        """InputError naming the field and value for anything a cost cannot use (any Python type)."""
        pixels = self.designated_pixels is not None or self.goal_pixels is not None
        if pixels == (self.goal_image is not None):
            raise InputError("a goal is either designated_pixels with goal_pixels, or a goal_image "
                             f"(got pixels: {pixels}, goal image: {self.goal_image is not None})")
        if pixels:
            for name in ("designated_pixels", "goal_pixels"):
                value = getattr(self, name)
                if not isinstance(value, np.ndarray) or value.ndim != 2 or value.shape[1:] != (2,) or \
                        len(value) == 0 or not np.issubdtype(value.dtype, np.number):
                    raise InputError(f"{name} must be (D, 2) pixel coordinates (u, v) with D >= 1, "
                                     f"got {getattr(value, 'shape', type(value).__name__)}")
                if not np.all(np.isfinite(value)):
                    raise InputError(f"{name} contains non-finite values: {value.tolist()[:4]}")
            if self.designated_pixels.shape != self.goal_pixels.shape:
                raise InputError(f"designated_pixels {self.designated_pixels.shape} and goal_pixels "
                                 f"{self.goal_pixels.shape} must pair up")
            if len(self.designated_pixels) > max_pixels:
                raise InputError(f"{len(self.designated_pixels)} designated pixels exceed the limit "
                                 f"max_designated_pixels={max_pixels}")
            outside = (self.designated_pixels < 0) | (self.designated_pixels > image_size - 1)
            if outside.any():
                row = int(np.flatnonzero(outside.any(axis=1))[0])
                raise InputError(f"designated_pixels[{row}] = {self.designated_pixels[row].tolist()} (model pixels) "
                                 f"lies outside the model's {image_size}x{image_size} image (the camera's centre crop)")
            far = np.abs(self.goal_pixels - (image_size - 1) / 2) > 2 * image_size
            if far.any():
                row = int(np.flatnonzero(far.any(axis=1))[0])
                raise InputError(f"goal_pixels[{row}] = {self.goal_pixels[row].tolist()} (model pixels) is far outside "
                                 f"the model's {image_size}x{image_size} image")
        else:
            shape = (image_size, image_size, 3)
            image = self.goal_image
            if not isinstance(image, np.ndarray) or image.shape != shape or image.dtype != np.uint8:
                raise InputError(f"goal_image must be {shape} uint8 after preprocessing, got "
                                 f"{getattr(image, 'shape', type(image).__name__)} {getattr(image, 'dtype', '')}")
        if self.step_weights is not None:
            weights = self.step_weights
            if not isinstance(weights, np.ndarray) or weights.shape != (horizon,) or \
                    not np.issubdtype(weights.dtype, np.number) or not np.all(np.isfinite(weights)) or \
                    (weights < 0).any() or (weights > MAX_STEP_WEIGHT).any():
                shown = np.asarray(weights).tolist()[:8] if isinstance(weights, np.ndarray) else weights
                raise InputError(f"step_weights must be {horizon} values from 0 to {MAX_STEP_WEIGHT:g} (one per "
                                 f"step), got {shown!r:.60}")

    def weights(self, horizon: int) -> np.ndarray:
        if self.step_weights is not None:
            return np.asarray(self.step_weights, dtype=np.float32)
        if self.uses_pixels:
            weights = np.ones(horizon, np.float32)
            weights[-1] = FINAL_WEIGHT
        else:
            weights = np.zeros(horizon, np.float32)
            weights[-1] = 1.0
        return weights


@dataclass
class Score:
    costs: torch.Tensor                       # (N,)
    step_costs: torch.Tensor                  # (N, T), unweighted
    pixel_positions: torch.Tensor | None      # (N, T, D, 2) expected u, v of each designated pixel


def pixel_maps_at(pixels: np.ndarray, size: int) -> torch.Tensor:
    """(D, 2) pixels (u, v) to (D, S, S) maps of unit mass, bilinear: one-hot at integer pixels."""
    pixels = np.asarray(pixels, dtype=np.float64)
    maps = torch.zeros(len(pixels), size, size)
    for d, (u, v) in enumerate(pixels):
        u0, v0 = int(np.floor(u)), int(np.floor(v))
        for du, dv in ((0, 0), (1, 0), (0, 1), (1, 1)):
            weight = (1 - abs(u - u0 - du)) * (1 - abs(v - v0 - dv))
            if weight > 0:
                maps[d, v0 + dv, u0 + du] += weight
    return maps


def _grid(size: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    coords = torch.arange(size, dtype=torch.float32, device=device)
    return coords[None, :].expand(size, size), coords[:, None].expand(size, size)  # u, v


def _normalised(maps: torch.Tensor) -> torch.Tensor:
    # The model's own mask keeps some mass on the previous frame, so the sum is never 0 in practice.
    return maps / maps.sum(dim=(-2, -1), keepdim=True).clamp_min(1e-12)


def expected_positions(maps: torch.Tensor) -> torch.Tensor:
    """(..., S, S) maps to (..., 2) expected (u, v) of the renormalised map."""
    return _positions(_normalised(maps.float()))


def expected_distances(maps: torch.Tensor, goal_pixels: np.ndarray) -> torch.Tensor:
    """(..., D, S, S) maps and (D, 2) goals to (..., D) expected distances E||p - goal||."""
    return _distances(_normalised(maps.float()), goal_pixels)


def _positions(p: torch.Tensor) -> torch.Tensor:
    u, v = _grid(p.shape[-1], p.device)
    return torch.stack([(p * u).sum(dim=(-2, -1)), (p * v).sum(dim=(-2, -1))], dim=-1)


def _distances(p: torch.Tensor, goal_pixels: np.ndarray) -> torch.Tensor:
    u, v = _grid(p.shape[-1], p.device)
    goals = torch.as_tensor(np.asarray(goal_pixels), dtype=torch.float32, device=p.device)
    distance = torch.hypot(u - goals[:, 0, None, None], v - goals[:, 1, None, None])  # (D, S, S)
    return (p * distance).sum(dim=(-2, -1))


def score(prediction: Prediction, goal: Goal) -> Score:
    """One cost per candidate of a prediction (made with ``goal``'s pixel maps where it has pixels)."""
    horizon = prediction.frames.shape[1]
    weights = torch.as_tensor(goal.weights(horizon), device=prediction.frames.device)
    if goal.uses_pixels:
        if prediction.pixel_maps is None:
            raise InputError("the prediction carries no pixel_maps; imagine it with pixel_maps_at(designated_pixels)")
        p = _normalised(prediction.pixel_maps.float())  # once for both expectations
        step_costs = _distances(p, goal.goal_pixels).sum(dim=-1)
        positions = _positions(p)
    else:
        target = torch.from_numpy(to_model_input(goal.goal_image)).to(prediction.frames.device)
        step_costs = ((prediction.frames.float().clamp(0, 1) - target) ** 2).mean(dim=(2, 3, 4))
        positions = None
    return Score(step_costs @ weights, step_costs, positions)


def over_samples(costs: torch.Tensor, worst_fraction: float = 1.0) -> torch.Tensor:
    """(N, S) each sample's cost -> (N,): the mean of each candidate's ceil(worst_fraction * S) costliest
    samples; 1 is the mean over all of them, 0.25 the mean of the worst quarter (CVaR at 75 %)."""
    if not 0 < worst_fraction <= 1:
        raise InputError(f"worst_fraction must be in (0, 1], got {worst_fraction!r}")
    keep = max(1, int(np.ceil(worst_fraction * costs.shape[1] - 1e-9)))
    return costs.topk(keep, dim=1).values.mean(dim=1)
