"""Visual MPC: plan with CEM through a scoring function, execute the first steps, replan warm.

The planner searches over planar moves of the gripper at its current height (the
pushes of the training data), turned into the model's actions, absolute
commanded poses [x, y, z, pitch, yaw] (``vidpred_ros.robot.vectors``), by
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
from vidpred_ros.options import check, option
from vidpred_ros.plan.cem import CEMConfig, CEMResult, SampleSchedule, cem, expand, shift_plan
from vidpred_ros.plan.mppi import mppi

#: Scores (N, T, A) candidate action sequences (absolute poses), returns (N,) costs.
ScoreFunction = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class PlanarMoves:
    """Candidate actions as moves of at most ``max_step`` metres per step in x and y, inside a box."""

    workspace_low: tuple[float, float]
    workspace_high: tuple[float, float]
    max_step: float

    def __post_init__(self) -> None:
        if not self.max_step > 0:
            raise InputError(f"max_step must be positive, got {self.max_step}")
        if not all(lo < hi for lo, hi in zip(self.workspace_low, self.workspace_high, strict=True)):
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


@dataclass(frozen=True)
class PlannerOptions:
    """The planner's search: the one owner of these defaults for plan-demo, bench-plan and the planner node.

    Sized for a 2-core CPU; visual foresight on a GPU uses 200-800 samples over
    5 distinct actions x 3 (docs/planning.md).
    """

    samples: int = option(100, "CEM samples per iteration", low=1)
    iterations: int = option(3, "CEM iterations per plan", low=1)
    elites: int = option(10, "CEM elites refitted per iteration", low=1)
    distinct_actions: int = option(4, "distinct actions per plan", low=1)
    action_repeat: int = option(2, "control steps each distinct action is held", low=1)
    execute_steps: int = option(2, "actions executed before replanning", low=1)
    max_step: float = option(0.015, "largest move per control step in x and y (m)", above=0.0)
    method: str = option("cem", "search: cem (refit to the elites) or mppi (every sample weighted by "
                                "exp(-cost / lambda), Williams et al. 2017)", choices=("cem", "mppi"))
    keep_spread: bool = option(True, "a replan starts from the last plan's unexecuted tail with its spread "
                                     "(at least a tenth of the step range), not the initial spread")
    temperature: float = option(0.1, "mppi: lambda as a fraction of each iteration's mean cost above its "
                                     "cheapest sample", above=0.0)
    model_samples: int = option(1, "futures a stochastic model imagines per candidate, each candidate scored over "
                                   "them (a deterministic model has one)", low=1)
    worst_fraction: float = option(1.0, "a candidate's cost: the mean of this fraction of its costliest futures "
                                        "(1: the mean of all; 0.25: the worst quarter, risk-averse)", above=0.0,
                                   high=1.0)

    def __post_init__(self) -> None:
        check(self)
        if self.elites > self.samples:
            raise InputError(f"elites ({self.elites}) cannot exceed samples ({self.samples})")
        if self.execute_steps > self.horizon:
            raise InputError(f"execute_steps={self.execute_steps} exceeds the plan horizon {self.horizon} "
                             f"(distinct_actions x action_repeat)")

    @property
    def horizon(self) -> int:
        return self.distinct_actions * self.action_repeat


@dataclass(frozen=True)
class ControlOptions:
    """Where the plan meets the robot: the planner node's own parameters (the search's are ``PlannerOptions``)."""

    # No default workspace: moving a real arm needs its own (config/visual_mpc.yaml has the simulator's).
    workspace_low: tuple[float, ...] = option(help="x, y lower bounds of the tool (m, base frame)", length=2)
    workspace_high: tuple[float, ...] = option(help="x, y upper bounds of the tool (m, base frame)", length=2)
    rate_hz: float = option(10.0, "control rate: the model's frame rate", above=0.0)
    plan_seconds: float = option(15.0, "time budget of one plan: CEM iterations are sized to what the predictor "
                                       "estimates it can do in it (full samples while they fit, then what fits), "
                                       "and the best plan so far is taken when it is spent", above=0.0)
    service_timeout: float = option(30.0, "seconds to wait for one predictor call", above=0.0)
    seed: int = option(0, "CEM random seed", low=0)

    def __post_init__(self) -> None:
        check(self)


class VisualMPC:
    """Replanning CEM or MPPI over planar moves; ``executed`` shifts the last plan (its mean, and its spread
    where ``keep_spread``) into the next warm start."""

    def __init__(self, moves: PlanarMoves, options: PlannerOptions = PlannerOptions(), seed: int = 0):
        self.moves, self.options = moves, options
        self.config = CEMConfig(options.samples, options.iterations, options.elites, options.distinct_actions,
                                options.action_repeat, **moves.cem_bounds())
        self.rng = np.random.default_rng(seed)
        self.warm_start: np.ndarray | None = None
        self.warm_std: np.ndarray | None = None

    @property
    def horizon(self) -> int:
        return self.config.horizon

    def plan(self, commanded: np.ndarray, score: ScoreFunction, schedule: SampleSchedule | None = None) -> PlanStep:
        """The best plan from ``commanded``; ``schedule`` sizes the iterations (a time budget)."""
        start = time.perf_counter()

        def cost(moves: np.ndarray) -> np.ndarray:
            return score(self.moves.to_actions(commanded, moves))

        if self.options.method == "mppi":
            result = mppi(cost, self.config, self.rng, self.options.temperature, self.warm_start, schedule,
                          self.warm_std)
        else:
            result = cem(cost, self.config, self.rng, self.warm_start, schedule, self.warm_std)
        self.warm_start = result.mean
        self.warm_std = result.std if self.options.keep_spread else None
        return PlanStep(self.moves.to_actions(commanded, result.actions), result.cost, result,
                        time.perf_counter() - start)

    def executed(self, steps: int) -> None:
        if self.warm_start is not None:
            self.warm_start = shift_plan(self.warm_start, steps, self.config)
        if self.warm_std is not None:
            self.warm_std = shift_plan(self.warm_std, steps, self.config,
                                       self.config.initial_std * self.config.half_range())

    def random_plan(self, commanded: np.ndarray) -> np.ndarray:
        """The random-actions baseline: one plan drawn uniformly from the same space, as absolute poses."""
        knots = self.rng.uniform(self.config.low, self.config.high,
                                 size=(self.config.distinct_actions, self.config.action_dim))
        return self.moves.to_actions(commanded, expand(knots, self.config.action_repeat))
