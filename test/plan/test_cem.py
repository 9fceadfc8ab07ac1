"""CEM and the replanning loop on costs whose minimum is known."""

import numpy as np
import pytest

from vidpred_ros.errors import InputError
from vidpred_ros.plan.cem import CEMConfig, cem, expand, shift_plan
from vidpred_ros.plan.mpc import PlanarMoves, PlannerOptions, VisualMPC

TARGET = np.array([0.3, -0.2])


def quadratic(sequences: np.ndarray) -> np.ndarray:
    """Every step should be TARGET: (N, T, 2) -> (N,)."""
    return ((sequences - TARGET) ** 2).sum(axis=(1, 2))


def test_cem_finds_the_minimum_of_a_quadratic() -> None:
    config = CEMConfig(samples=200, iterations=6, elites=10, distinct_actions=3, action_repeat=2,
                       low=(-1.0, -1.0), high=(1.0, 1.0))
    result = cem(quadratic, config, np.random.default_rng(0))
    assert result.actions.shape == (6, 2) and result.evaluations == 1200
    np.testing.assert_allclose(result.actions, np.tile(TARGET, (6, 1)), atol=0.05)
    np.testing.assert_allclose(result.mean, np.tile(TARGET, (3, 1)), atol=0.05)
    assert result.cost == pytest.approx(quadratic(result.actions[None])[0])
    bests = [best for best, _ in result.iteration_costs]
    elite_means = [mean for _, mean in result.iteration_costs]
    assert bests[-1] < bests[0] and elite_means[-1] < elite_means[0] / 100


def test_samples_respect_the_bounds_and_repeat_each_knot() -> None:
    seen = []

    def record(sequences: np.ndarray) -> np.ndarray:
        seen.append(sequences)
        return np.zeros(len(sequences))

    config = CEMConfig(samples=50, iterations=2, elites=5, distinct_actions=2, action_repeat=3, low=(0.0,), high=(0.1,))
    cem(record, config, np.random.default_rng(1))
    sequences = np.concatenate(seen)
    assert sequences.shape == (100, 6, 1) and sequences.min() >= 0.0 and sequences.max() <= 0.1
    np.testing.assert_array_equal(sequences[:, 0], sequences[:, 2])
    np.testing.assert_array_equal(sequences[:, 3], sequences[:, 5])


def test_warm_start_mean_is_always_a_candidate_and_shifts_by_executed_steps() -> None:
    config = CEMConfig(samples=20, iterations=1, elites=2, distinct_actions=3, action_repeat=2,
                       low=(-1.0,), high=(1.0,))
    warm = np.array([[0.5], [0.25], [-0.5]])
    first = []
    cem(lambda s: first.append(s) or np.arange(len(s), dtype=float), config, np.random.default_rng(2), warm)
    np.testing.assert_array_equal(first[0][0], expand(warm, 2))
    np.testing.assert_array_equal(shift_plan(warm, 2, config), [[0.25], [-0.5], [0.0]])  # one knot on, centre padded
    np.testing.assert_array_equal(shift_plan(warm, 1, config), [[0.5], [0.25], [-0.5]])  # half a knot: same knots
    np.testing.assert_array_equal(shift_plan(warm, 6, config), [[0.0], [0.0], [0.0]])


SIZES = {"samples": 10, "iterations": 1, "elites": 2, "distinct_actions": 2, "action_repeat": 1}


@pytest.mark.parametrize("options,message", [
    ({"samples": 0}, "samples must be positive"),
    ({"elites": 30, "samples": 20}, "elites .30. cannot exceed samples"),
    ({"low": (1.0,), "high": (0.0,)}, "low < high"),
    ({"min_std": 0.9, "initial_std": 0.5}, "min_std <= initial_std"),
])
def test_bad_cem_configs_are_named(options: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        CEMConfig(**{**SIZES, **options})


def test_a_cost_function_that_returns_the_wrong_shape_is_named() -> None:
    with pytest.raises(InputError, match="must return 10 finite costs"):
        cem(lambda s: np.zeros(3), CEMConfig(**SIZES), np.random.default_rng(0))
    with pytest.raises(InputError, match="1 non-finite"):
        cem(lambda s: np.r_[np.nan, np.zeros(9)], CEMConfig(**SIZES), np.random.default_rng(0))


MOVES = PlanarMoves(workspace_low=(0.3, -0.2), workspace_high=(0.8, 0.2), max_step=0.02)


def test_planar_moves_accumulate_from_the_commanded_pose_and_stay_in_the_workspace() -> None:
    commanded = np.array([0.5, 0.1, 0.075, 1.57, 0.0], np.float32)
    actions = MOVES.to_actions(commanded, np.array([[[0.02, 0.02], [0.02, 0.02], [0.0, -0.01]]]))
    np.testing.assert_allclose(actions[0, :, :2], [[0.52, 0.12], [0.54, 0.14], [0.54, 0.13]], atol=1e-6)
    np.testing.assert_allclose(actions[0, :, 2:], np.tile(commanded[2:], (3, 1)), atol=1e-6)
    far = MOVES.to_actions(commanded, np.full((1, 20, 2), 0.02))
    assert far[0, -1, 0] == pytest.approx(0.8) and far[0, -1, 1] == pytest.approx(0.2)
    with pytest.raises(InputError, match="workspace_low"):
        PlanarMoves((0.5, 0.0), (0.4, 0.1), 0.01)


def test_visual_mpc_drives_the_gripper_to_a_goal_by_replanning() -> None:
    goal = np.array([0.62, -0.05])
    mpc = VisualMPC(MOVES, PlannerOptions(samples=60, iterations=3, elites=6, distinct_actions=3, action_repeat=2),
                    seed=0)
    commanded = np.array([0.5, 0.05, 0.075, 1.57, 0.0], np.float32)

    def score(actions: np.ndarray) -> np.ndarray:  # the last pose's distance to the goal, like a pixel cost
        return np.linalg.norm(actions[:, :, :2] - goal, axis=-1) @ np.r_[np.ones(5), 10.0]

    for _ in range(8):
        step = mpc.plan(commanded, score)
        assert step.actions.shape == (6, 5) and step.seconds >= 0
        commanded = step.actions[1]  # execute two steps
        mpc.executed(2)
    assert np.linalg.norm(commanded[:2] - goal) < 0.02  # from 0.156 m away
    random_plan = mpc.random_plan(commanded)
    assert random_plan.shape == (6, 5) and np.all(np.abs(np.diff(random_plan[:, :2], axis=0)) <= 0.02 + 1e-6)
