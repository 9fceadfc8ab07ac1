"""Model-predictive path integral control over the same plans as CEM (docs/planning.md).

Williams et al., "Information Theoretic MPC for Model-Based Reinforcement Learning" (ICRA 2017), and the
VP2 benchmark's default planner (Tian et al., "A Control-Centric Benchmark for Video Prediction", ICLR
2023): each iteration perturbs the current plan with Gaussian noise of a fixed spread, and moves it to
the average of all samples weighted by exp(-cost / lambda), instead of refitting to a few elites. Every
sample counts, and the spread does not collapse, so the plan carried to the next replan keeps
searching around itself.

lambda here is ``temperature`` times the iteration's mean cost above its cheapest sample: a
temperature that does not depend on the cost's units (designated-pixel distances, pixel errors), where
the paper's lambda is an absolute one tuned per task.
"""

from __future__ import annotations

import numpy as np

from vidpred_ros.errors import InputError
from vidpred_ros.plan.cem import CEMConfig, CEMResult, CostFunction, SampleSchedule, search


def path_integral_weights(costs: np.ndarray, temperature: float) -> np.ndarray:
    """exp(-(c - min c) / lambda), normalised, with lambda = temperature x (mean c - min c)."""
    if not temperature > 0:
        raise InputError(f"MPPI temperature must be positive, got {temperature}")
    excess = costs - costs.min()
    spread = float(excess.mean())
    if spread <= 0:  # every sample costs the same: the plain average
        return np.full(len(costs), 1.0 / len(costs))
    weights = np.exp(-excess / (temperature * spread))
    return weights / weights.sum()


def mppi(cost_fn: CostFunction, config: CEMConfig, rng: np.random.Generator, temperature: float,
         initial_mean: np.ndarray | None = None, schedule: SampleSchedule | None = None,
         initial_std: np.ndarray | None = None) -> CEMResult:
    """Minimise ``cost_fn`` with MPPI: the sampling, warm start and time budget of ``cem.search``, the
    spread fixed at its start (``config.initial_std``, or a warm start's)."""
    path_integral_weights(np.zeros(1), temperature)  # checks the temperature before any cost is paid

    def refit(knots, costs, order, mean, std):
        return np.einsum("n,nkp->kp", path_integral_weights(costs, temperature), knots), std

    return search(cost_fn, config, rng, refit, initial_mean, schedule, initial_std)
