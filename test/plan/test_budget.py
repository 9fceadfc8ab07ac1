"""A plan within its time budget: CEM sized to the time left, anytime when time runs out or a call is refused."""

import numpy as np
import pytest

from vidpred_ros.errors import InputError
from vidpred_ros.plan.budget import PlanBudget
from vidpred_ros.plan.cem import CEMConfig, Interrupted, cem

CONFIG = CEMConfig(samples=100, iterations=3, elites=10, distinct_actions=2, action_repeat=2, low=(-1.0,), high=(1.0,))


class Clock:
    """Time that passes only as the fake scorer spends it: seconds per candidate."""

    def __init__(self, per_candidate: float):
        self.now, self.per_candidate = 0.0, per_candidate

    def __call__(self) -> float:
        return self.now

    def score(self, sequences: np.ndarray) -> np.ndarray:
        self.now += self.per_candidate * len(sequences)
        return ((sequences - 0.3) ** 2).sum(axis=(1, 2))


def plan(seconds: float, per_candidate: float):
    clock = Clock(per_candidate)
    budget = PlanBudget(seconds, CONFIG.samples, 2 * CONFIG.elites, lambda n: clock.per_candidate, clock)
    return cem(clock.score, CONFIG, np.random.default_rng(0), schedule=budget), budget, clock


def test_full_iterations_while_they_fit_then_what_fits_then_the_best_so_far() -> None:
    result, budget, clock = plan(seconds=10.0, per_candidate=0.01)  # 300 candidates take 3 s: all fit
    assert result.samples == [100, 100, 100] and not result.interrupted and not budget.late
    result, budget, clock = plan(seconds=2.5, per_candidate=0.01)  # two full iterations and half of one
    assert result.samples == [100, 100, 50] and clock.now <= 2.5 + 1e-9
    result, budget, clock = plan(seconds=2.1, per_candidate=0.01)  # 10 left: fewer than 2 x elites
    assert result.samples == [100, 100] and "no time left for iteration 3" in result.interrupted
    assert result.cost == pytest.approx(min(c for c, _ in result.iteration_costs))


def test_a_budget_too_small_for_one_iteration_plans_late_with_the_fewest_samples() -> None:
    result, budget, clock = plan(seconds=0.05, per_candidate=0.01)
    assert result.samples == [20] and budget.late and np.isfinite(result.cost)


def test_a_call_refused_for_time_ends_the_plan_with_the_best_so_far() -> None:
    calls = []

    def score(sequences: np.ndarray) -> np.ndarray:
        calls.append(len(sequences))
        if len(calls) == 2:
            raise Interrupted("the predictor refused: over max_request_seconds")
        return ((sequences - 0.3) ** 2).sum(axis=(1, 2))

    result = cem(score, CONFIG, np.random.default_rng(0))
    assert result.samples == [100] and "iteration 2: the predictor refused" in result.interrupted
    with pytest.raises(Interrupted, match="refused"):  # nothing finished: no plan
        cem(lambda s: (_ for _ in ()).throw(Interrupted("refused")), CONFIG, np.random.default_rng(0))
    with pytest.raises(InputError, match="must return 100 finite costs"):  # other errors are not anytime
        cem(lambda s: np.full(len(s), np.nan), CONFIG, np.random.default_rng(0))


def test_budget_arguments_are_checked() -> None:
    with pytest.raises(InputError, match="budget must be positive"):
        PlanBudget(0.0, 100, 20, lambda n: 0.01)
    with pytest.raises(InputError, match=r"min_samples must be in \[1, samples=100\]"):
        PlanBudget(1.0, 100, 200, lambda n: 0.01)
