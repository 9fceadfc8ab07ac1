"""MPPI against its formula and on a known optimum; warm starts that keep their spread."""

import numpy as np
import pytest

from vidpred_ros.errors import InputError
from vidpred_ros.plan.cem import CEMConfig, cem, shift_plan
from vidpred_ros.plan.mpc import PlanarMoves, PlannerOptions, VisualMPC
from vidpred_ros.plan.mppi import mppi, path_integral_weights

CONFIG = CEMConfig(samples=200, iterations=5, elites=10, distinct_actions=3, action_repeat=2,
                   low=(-1.0, -1.0), high=(1.0, 1.0))


def test_path_integral_weights_follow_the_formula() -> None:
    costs = np.array([3.0, 1.0, 2.0, 6.0])
    weights = path_integral_weights(costs, 0.5)
    lam = 0.5 * np.mean(costs - 1.0)
    expected = np.exp(-(costs - 1.0) / lam)
    np.testing.assert_allclose(weights, expected / expected.sum())
    np.testing.assert_allclose(path_integral_weights(np.full(4, 7.0), 0.5), 0.25)
    with pytest.raises(InputError, match="temperature must be positive"):
        path_integral_weights(costs, 0.0)


def test_mppi_finds_a_known_optimum_and_keeps_its_spread() -> None:
    target = np.array([[0.3, -0.2], [0.5, 0.1], [-0.4, 0.6]])

    def cost(sequences: np.ndarray) -> np.ndarray:
        return np.square(sequences[:, ::2] - target).sum(axis=(1, 2))

    result = mppi(cost, CONFIG, np.random.default_rng(0), temperature=0.1)
    assert np.abs(result.mean - target).max() < 0.1
    assert result.iteration_costs[-1][0] < result.iteration_costs[0][0]
    np.testing.assert_allclose(result.std, CONFIG.initial_std * CONFIG.half_range()[None].repeat(3, 0))
    with pytest.raises(InputError, match="temperature must be positive"):
        mppi(cost, CONFIG, np.random.default_rng(0), temperature=-1.0)


def test_a_warm_start_keeps_the_shifted_spread_above_its_floor() -> None:
    std = np.array([[0.01], [0.3], [0.05]])
    config = CEMConfig(samples=4, iterations=1, elites=2, distinct_actions=3, action_repeat=2)
    shifted = shift_plan(std, 2, config, padding=[0.5])
    np.testing.assert_array_equal(shifted, [[0.3], [0.05], [0.5]])  # one knot on, the new one at the start spread
    seen = []
    cem(lambda s: seen.append(s) or np.zeros(len(s)), config, np.random.default_rng(0),
        initial_mean=np.zeros((3, 1)), initial_std=std)
    spread = np.abs(seen[0][2:, ::2, 0]).max(axis=0)  # the sampled knots, mean and centre aside
    assert spread[0] <= 0.1 * 4 and spread[1] > spread[0] * 0.5  # the first knot's 0.01 raised to 0.1 of the range


def test_replanning_with_the_kept_spread_reaches_a_lower_cost_in_one_iteration() -> None:
    """The optimum drifts a little between replans, as the scene does when one step is executed: CEM
    searching the shifted plan's narrow spread beats restarting at the initial spread, iteration for
    iteration. (MPPI's spread is fixed: it keeps it either way.)"""
    moves = PlanarMoves((-1.0, -1.0), (1.0, 1.0), max_step=0.1)
    first = {}
    for keep_spread in (True, False):
        options = PlannerOptions(samples=30, iterations=1, elites=5, distinct_actions=4, action_repeat=1,
                                 execute_steps=1, keep_spread=keep_spread)
        totals = []
        for seed in range(8):
            mpc, rng = VisualMPC(moves, options, seed), np.random.default_rng(100 + seed)
            goal = rng.uniform(-0.06, 0.06, size=(4, 2))
            for replan in range(6):
                goal = goal + rng.normal(0, 0.003, size=goal.shape)
                origin = np.zeros(5)

                def score(actions: np.ndarray, goal: np.ndarray = goal) -> np.ndarray:
                    steps = np.diff(np.concatenate([np.zeros((len(actions), 1, 2)), actions[..., :2]], 1), axis=1)
                    return np.square(steps - goal).sum(axis=(1, 2))

                found = mpc.plan(origin, score)
                mpc.executed(0)  # the same plan window again: the drift is what changes
                if replan >= 2:
                    totals.append(found.cost)
        first[keep_spread] = float(np.mean(totals))
    assert first[True] < 0.7 * first[False], first
