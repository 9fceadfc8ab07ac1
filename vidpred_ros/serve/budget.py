"""The time budget's estimate: what a request of any shape takes on this machine now.

Calibrated at warm-up on chunks as wide as the served ones, then following the
machine's load chunk by chunk; ``PredictorCore`` refuses requests whose estimate
exceeds ``max_request_seconds`` and probes the machine when it is idle after a
refusal (docs/ros.md, "A time budget").
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

#: Steps of the warm-up's rollouts (as wide as the served chunks), and of an idle probe's one chunk.
WARM_UP_STEPS, PROBE_STEPS = 4, 2
#: Seconds without work before an idle probe runs, and between probes while requests are refused for time.
PROBE_IDLE_S, PROBE_RETRY_S, PROBE_RETRY_MAX_S = 1.0, 2.0, 8.0
#: How far (in log) one chunk moves the load towards what it took: a few chunks follow a change, and one
#: slow chunk on a busy machine does not make the next estimate a guess of its own.
LOAD_STEP = 0.35
#: Seconds after which an estimate is re-measured at the next idle moment even without refusals.
PROBE_STALE_S = 60.0


@dataclass
class RolloutCost:
    """Seconds a rollout takes on this machine now, for any request shape.

    A request costs the context's encoding, then for each chunk of ``width``
    candidates ``steps x (per_step + width x (per_candidate_step + pixels x
    per_pixel_step))``: the fixed part of a step is the operators' dispatch, which
    a wide chunk shares, so a one-candidate call says little about a planner's
    hundred. That shape is calibrated at warm-up; ``load``, how much slower than
    then the machine runs now, follows every chunk that runs (requests stopped at
    their deadline included), ``LOAD_STEP`` of the way (in log) per chunk, so a hog
    that starts or stops is followed within a few chunks; a probe, run when the
    node is idle to re-measure on purpose, sets it.
    """

    encode: float = 0.0
    per_step: float = 0.0
    per_candidate_step: float = 0.0
    per_pixel_step: float = 0.0
    load: float = 1.0
    updated: float = float("-inf")   # time.monotonic() of the last observation
    reference: float = 0.0           # seconds of the warm-up's widest chunk: a chunk's weight as evidence

    def chunk_seconds(self, width: int, steps: int, pixels: int) -> float:
        """One chunk at the calibrated load."""
        return steps * (self.per_step + width * (self.per_candidate_step + pixels * self.per_pixel_step))

    def estimate(self, candidates: int, horizon: int, pixels: int, chunk: int) -> float:
        """A whole request: the encoding and every chunk, at the current load."""
        full, rest = divmod(candidates, chunk)
        work = self.encode + full * self.chunk_seconds(chunk, horizon, pixels)
        return self.load * (work + (self.chunk_seconds(rest, horizon, pixels) if rest else 0.0))

    def observe(self, seconds: float, width: int, steps: int, pixels: int, weight: float = LOAD_STEP,
                now: float | None = None) -> None:
        """A chunk that took ``seconds``: the load moves ``weight`` of the way (in log) to what it says, less
        for a chunk smaller than the reference one (a one-candidate call's fixed costs say little of a
        planner's hundred)."""
        expected = self.chunk_seconds(width, steps, pixels)
        if self.reference > 0:
            weight *= min(1.0, expected / self.reference)
        if expected > 0 and seconds > 0:
            ratio = float(np.clip(seconds / expected, 0.05, 20.0))
            self.load = float(np.exp((1 - weight) * np.log(self.load) + weight * np.log(ratio)))
            self.updated = time.monotonic() if now is None else now

    @classmethod
    def calibrated(cls, encode: float, wide: tuple[int, float], narrow: tuple[int, float], pixels: tuple[int, float],
                   steps: int, now: float | None = None) -> "RolloutCost":
        """From the warm-up's timings: the encoding alone, then chunks of (width, seconds) over ``steps`` steps,
        ``wide`` and ``narrow`` without pixels and ``pixels`` (count, seconds) as wide as ``wide``."""
        (width, wide_s), (small, narrow_s) = wide, narrow
        per_wide, per_narrow = wide_s / steps, narrow_s / steps
        slope = (per_wide - per_narrow) / (width - small) if width > small else 0.0
        if slope <= 0 or slope * width > per_wide:  # noise: charge it all per candidate
            slope = per_wide / width
        count, pixels_s = pixels
        per_pixel = max(0.0, pixels_s - wide_s) / (steps * width * count) if count else 0.0
        return cls(encode=encode, per_step=per_wide - slope * width, per_candidate_step=slope,
                   per_pixel_step=per_pixel, updated=time.monotonic() if now is None else now, reference=wide_s)
