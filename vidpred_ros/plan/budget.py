"""A plan's time budget: CEM sized to what the scorer can do in the seconds a plan may take.

A robot replans on a period; a plan that comes late is a plan for a scene that
has moved on. Before each CEM iteration the budget asks what one candidate
costs now (the predictor node estimates it from its own measured rollouts, so
the answer follows the machine's load) and gives the iteration its full
samples while they fit in the time left, then what fits of the rest in one
smaller iteration, then none: the search ends with the best plan so far. The
first iteration is never skipped: with too little time for even
``min_samples`` it draws those and the plan is late (``late`` says so).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from vidpred_ros.errors import InputError


@dataclass
class PlanBudget:
    seconds: float                              # the plan's period
    samples: int                                # CEM's samples per iteration, when they fit
    min_samples: int                            # fewest an iteration is worth (more than the elites)
    seconds_per_sample: Callable[[int], float]  # what n candidates cost now, per candidate
    clock: Callable[[], float] = time.monotonic
    start: float = field(default=float("nan"))
    late: bool = False

    def __post_init__(self) -> None:
        if not self.seconds > 0:
            raise InputError(f"a plan's budget must be positive, got {self.seconds} s")
        if not 1 <= self.min_samples <= self.samples:
            raise InputError(f"min_samples must be in [1, samples={self.samples}], got {self.min_samples}")
        if self.start != self.start:  # NaN: from now
            self.start = self.clock()

    def left(self) -> float:
        return self.start + self.seconds - self.clock()

    def __call__(self, iteration: int) -> int:
        """Samples for this iteration (0: stop here)."""
        per = self.seconds_per_sample(self.samples)
        fit = int(self.left() / per) if per > 0 else self.samples
        if fit >= self.samples:
            return self.samples
        if fit >= self.min_samples:
            return fit
        if iteration == 0:
            self.late = True
            return self.min_samples
        return 0
