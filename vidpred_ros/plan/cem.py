"""The cross-entropy method over action sequences, as visual foresight uses it (docs/planning.md).

A plan is ``distinct_actions`` knots of a P-dimensional action, each held for
``action_repeat`` steps. Each iteration samples ``samples`` plans from a
diagonal Gaussian (clipped to the bounds), beside its mean and the bounds'
centre, scores them all in one call, and refits the Gaussian to the
``elites`` cheapest. ``search`` is that loop with the refit as a parameter, so
MPPI (``plan/mppi.py``) shares its sampling, time budget and warm start. Plain
NumPy: the cost function may be an in-process model or a ROS service.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vidpred_ros.errors import InputError

#: Scores (N, T, P) action sequences, returns (N,) costs (lower is better).
CostFunction = Callable[[np.ndarray], np.ndarray]
#: Samples to draw at an iteration (its index); 0 ends the search with the best plan so far.
SampleSchedule = Callable[[int], int]


class Interrupted(InputError):
    """The cost function could not finish an iteration (out of time, or asked to stop): the best plan of the
    iterations before it stands, if there were any."""


@dataclass(frozen=True)
class CEMConfig:
    samples: int
    iterations: int
    elites: int
    distinct_actions: int
    action_repeat: int
    low: tuple[float, ...] = (-1.0,)
    high: tuple[float, ...] = (1.0,)
    #: Initial standard deviation as a fraction of each dimension's half range.
    initial_std: float = 0.5
    #: Refitted deviations never fall below this fraction of the half range, so the search stays alive.
    min_std: float = 0.02
    #: A warm start's kept deviations are at least this fraction of the half range: a search that had
    #: converged looks again around its plan as the scene moves on.
    restart_std: float = 0.1

    def __post_init__(self) -> None:
        for name in ("samples", "iterations", "elites", "distinct_actions", "action_repeat"):
            if int(getattr(self, name)) <= 0:
                raise InputError(f"CEM {name} must be positive, got {getattr(self, name)}")
        if self.elites > self.samples:
            raise InputError(f"CEM elites ({self.elites}) cannot exceed samples ({self.samples})")
        low, high = np.asarray(self.low, float), np.asarray(self.high, float)
        if low.shape != high.shape or low.ndim != 1 or not np.all(low < high):
            raise InputError(f"CEM bounds need low < high in every dimension, got low={self.low} high={self.high}")
        if not 0 < self.min_std <= self.initial_std:
            raise InputError(f"CEM needs 0 < min_std <= initial_std, got {self.min_std} and {self.initial_std}")
        if not self.min_std <= self.restart_std <= self.initial_std:
            raise InputError(f"CEM needs min_std <= restart_std <= initial_std, got {self.restart_std}")

    @property
    def horizon(self) -> int:
        return self.distinct_actions * self.action_repeat

    @property
    def action_dim(self) -> int:
        return len(self.low)

    def centre(self) -> np.ndarray:
        return (np.asarray(self.low) + np.asarray(self.high)) / 2

    def half_range(self) -> np.ndarray:
        return (np.asarray(self.high) - np.asarray(self.low)) / 2


@dataclass
class CEMResult:
    actions: np.ndarray        # (T, P) the cheapest sequence seen, knots repeated
    cost: float
    mean: np.ndarray           # (distinct_actions, P) the final distribution, for a warm start
    std: np.ndarray            # (distinct_actions, P)
    iteration_costs: list[tuple[float, float]] = field(default_factory=list)  # (best, elite mean) per iteration
    evaluations: int = 0
    seconds: float = 0.0
    samples: list[int] = field(default_factory=list)  # drawn at each iteration that finished
    interrupted: str = ""                               # why the search ended early, if it did


def expand(knots: np.ndarray, repeat: int) -> np.ndarray:
    """(..., K, P) knots to (..., K * repeat, P) steps."""
    return np.repeat(knots, repeat, axis=-2)


def shift_plan(knots: np.ndarray, executed_steps: int, config: CEMConfig,
               padding: np.ndarray | None = None) -> np.ndarray:
    """Warm start after executing steps: the rest of the plan's knots (a mean, or its deviations), padded
    with ``padding`` (default: the centre of the bounds)."""
    if executed_steps < 0:
        raise InputError(f"executed_steps must be >= 0, got {executed_steps}")
    steps = expand(knots, config.action_repeat)[executed_steps:]
    fill = config.centre() if padding is None else np.asarray(padding, float)
    rows = np.tile(fill, (config.horizon - len(steps), 1)) if len(steps) < config.horizon \
        else np.zeros((0, config.action_dim))
    return np.concatenate([steps, rows])[:config.horizon:config.action_repeat]


#: Refits the search distribution: (knots (N, K, P), costs (N,), their order, mean, std) -> (mean, std).
Refit = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def cem(cost_fn: CostFunction, config: CEMConfig, rng: np.random.Generator,
        initial_mean: np.ndarray | None = None, schedule: SampleSchedule | None = None,
        initial_std: np.ndarray | None = None) -> CEMResult:
    """Minimise ``cost_fn`` over action sequences with CEM; see ``search``."""
    floor = config.min_std * config.half_range()

    def refit(knots, costs, order, mean, std):
        elites = knots[order[:min(config.elites, len(costs))]]
        return elites.mean(axis=0), np.maximum(elites.std(axis=0), floor)

    return search(cost_fn, config, rng, refit, initial_mean, schedule, initial_std)


def search(cost_fn: CostFunction, config: CEMConfig, rng: np.random.Generator, refit: Refit,
           initial_mean: np.ndarray | None = None, schedule: SampleSchedule | None = None,
           initial_std: np.ndarray | None = None) -> CEMResult:
    """Minimise ``cost_fn`` over action sequences, sampling a diagonal Gaussian that ``refit`` moves.

    ``initial_mean`` and ``initial_std`` (K, P) warm-start the search (the deviations at least
    ``restart_std`` of the half range); without them it starts at the centre with ``initial_std``.
    ``schedule`` sizes each iteration (a time budget: ``plan.budget``); by default every one draws
    ``config.samples``. The search is anytime: an iteration the schedule gives no samples, or whose cost
    function raises ``Interrupted``, ends it with the best plan found so far (``Interrupted`` is raised on
    only when no iteration finished).
    """
    start = time.perf_counter()
    shape = (config.distinct_actions, config.action_dim)
    low, high = np.asarray(config.low), np.asarray(config.high)
    mean = np.tile(config.centre(), (config.distinct_actions, 1)) if initial_mean is None \
        else np.clip(np.asarray(initial_mean, dtype=float), low, high)
    std = np.tile(config.initial_std * config.half_range(), (config.distinct_actions, 1)) if initial_std is None \
        else np.maximum(np.asarray(initial_std, dtype=float), config.restart_std * config.half_range())
    for name, value in (("initial_mean", mean), ("initial_std", std)):
        if value.shape != shape:
            raise InputError(f"{name} must have shape {shape}, got {value.shape}")
    best_cost, best_knots = np.inf, mean
    history, drawn, interrupted = [], [], ""
    for iteration in range(config.iterations):
        samples = config.samples if schedule is None else int(schedule(iteration))
        if samples <= 0:
            if not drawn:
                raise Interrupted("the schedule gave the first iteration no samples")
            interrupted = f"no time left for iteration {iteration + 1}"
            break
        knots = np.clip(mean + std * rng.standard_normal((samples, *shape)), low, high)
        knots[0] = mean  # the current mean is always a candidate, so a warm start is never lost
        if samples > 1:
            knots[1] = config.centre()  # and so is the centre (for moves: holding still), so pushing on
            # must beat stopping, and a push never goes past a goal because nothing else was drawn
        try:
            costs = np.asarray(cost_fn(expand(knots, config.action_repeat)), dtype=float).reshape(-1)
        except Interrupted as error:
            if not drawn:
                raise
            interrupted = f"iteration {iteration + 1}: {error}"
            break
        if costs.shape != (samples,) or not np.all(np.isfinite(costs)):
            raise InputError(f"the cost function must return {samples} finite costs, got shape "
                             f"{costs.shape} with {int(np.sum(~np.isfinite(costs)))} non-finite")
        order = np.argsort(costs, kind="stable")
        if costs[order[0]] < best_cost:
            best_cost, best_knots = float(costs[order[0]]), knots[order[0]].copy()
        mean, std = refit(knots, costs, order, mean, std)
        history.append((float(costs[order[0]]), float(costs[order[:min(config.elites, samples)]].mean())))
        drawn.append(samples)
    return CEMResult(expand(best_knots, config.action_repeat), best_cost, mean, std, history, sum(drawn),
                     time.perf_counter() - start, drawn, interrupted)
