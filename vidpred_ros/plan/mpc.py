"""Visual MPC: plan with CEM through a scoring function, execute the first steps, replan warm.

The planner searches over planar moves of the gripper at its current height (the
pushes of the training data), turned into the model's actions, absolute
commanded poses [x, y, z, pitch, yaw] (``vidpred_ros.data.vectors``), by
accumulating the moves from the pose the robot is commanded to now. The scoring
function is whatever imagines and scores candidates: ``PredictorCore`` in
process, or the predictor node's service.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vidpred_ros.errors import InputError
from vidpred_ros.plan.cem import CEMConfig, CEMResult, cem, expand, shift_plan

#: Scores (N, T, A) candidate action sequences (absolute poses), returns (N,) costs.
ScoreFunction = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class PlanarMoves:
    """Candidate actions as moves of at most ``max_step`` metres per step in x and y, inside a box."""

    workspace_low: tuple[float, float]
    workspace_high: tuple[float, float]
    max_step: float = 0.015

    def __post_init__(self) -> None:
        if not self.max_step > 0:
            raise InputError(f"max_step must be positive, got {self.max_step}")
        if not all(lo < hi for lo, hi in zip(self.workspace_low, self.workspace_high)):
            raise InputError(f"workspace_low {self.workspace_low} must be below workspace_high {self.workspace_high}")

    def cem_bounds(self) -> dict[str, tuple[float, float]]:
        return {"low": (-self.max_step, -self.max_step), "high": (self.max_step, self.max_step)}

    def to_actions(self, commanded: np.ndarray, moves: np.ndarray) -> np.ndarray:
        """(..., T, 2) moves from the commanded pose vector (5,) to (..., T, 5) absolute float32 actions."""
        commanded = np.asarray(commanded, dtype=np.float64)
        xy = np.clip(commanded[:2] + np.cumsum(moves, axis=-2), self.workspace_low, self.workspace_high)
        rest = np.broadcast_to(commanded[2:], (*xy.shape[:-1], commanded.size - 2))
        return np.concatenate([xy, rest], axis=-1).astype(np.float32)


@dataclass
class PlanStep:
    actions: np.ndarray     # (T, 5) the best plan as absolute poses; execute its first steps
    cost: float
    cem: CEMResult
    seconds: float


class VisualMPC:
    """Replanning CEM over planar moves; ``executed`` shifts the last plan into the next warm start."""

    def __init__(self, moves: PlanarMoves, samples: int = 200, iterations: int = 3, elites: int = 10,
                 distinct_actions: int = 5, action_repeat: int = 3, seed: int = 0):
        self.moves = moves
        self.config = CEMConfig(samples, iterations, elites, distinct_actions, action_repeat, **moves.cem_bounds())
        self.rng = np.random.default_rng(seed)
        self.warm_start: np.ndarray | None = None

    @property
    def horizon(self) -> int:
        return self.config.horizon

    def plan(self, commanded: np.ndarray, score: ScoreFunction) -> PlanStep:
        start = time.perf_counter()
        result = cem(lambda moves: score(self.moves.to_actions(commanded, moves)), self.config, self.rng,
                     self.warm_start)
        self.warm_start = result.mean
        return PlanStep(self.moves.to_actions(commanded, result.actions), result.cost, result,
                        time.perf_counter() - start)

    def executed(self, steps: int) -> None:
        if self.warm_start is not None:
            self.warm_start = shift_plan(self.warm_start, steps, self.config)

    def random_plan(self, commanded: np.ndarray) -> np.ndarray:
        """The random-actions baseline: one plan drawn uniformly from the same space, as absolute poses."""
        knots = self.rng.uniform(self.config.low, self.config.high,
                                 size=(self.config.distinct_actions, self.config.action_dim))
        return self.moves.to_actions(commanded, expand(knots, self.config.action_repeat))
