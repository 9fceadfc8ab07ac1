"""Random pushing motions inside a workspace box, as 10 Hz commanded tool positions (the paper's appendix A).

The paper's 59,000 pushes were collected autonomously by two motion types: a
random push goes from a random point to another in a straight line; a sweep
starts on the box's border and meanders towards the middle. A motion lasts
3-5 s: it starts with the tool hovering over its start point, descends, pushes
and lifts. The simulator (``sim/record.py``) and the collector node
(``collect/collector.py``) draw their motions here, each in its own box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vidpred_ros.errors import InputError

MOTIONS = ("push", "sweep")


@dataclass(frozen=True)
class PushBox:
    """Where motions go: x, y within ``center`` +- ``half`` (m), pushing at ``push_height``, hovering at
    ``hover_height``, lifting at the end to ``lift_height`` (default: the hover height). Pushes start within
    0.75 of the half-size and stay within 0.85, sweeps start at 0.9."""

    center: tuple[float, float]
    half: tuple[float, float]
    push_height: float
    hover_height: float
    lift_height: float | None = None

    @property
    def lift_to(self) -> float:
        return self.hover_height if self.lift_height is None else self.lift_height

    def __post_init__(self) -> None:
        if not all(h > 0 for h in self.half):
            raise InputError(f"the push box's half-size must be positive, got {self.half}")
        if not self.hover_height > self.push_height:
            raise InputError(f"hover height {self.hover_height} must be above push height {self.push_height}")

    @classmethod
    def between(cls, low: tuple[float, ...], high: tuple[float, ...]) -> "PushBox":
        """The box from corners (x, y, z): pushing at the low z, hovering at the high z."""
        if not all(lo < hi for lo, hi in zip(low, high, strict=True)):
            raise InputError(f"workspace_low {tuple(low)} must be below workspace_high {tuple(high)} on every axis")
        center = tuple((lo + hi) / 2 for lo, hi in zip(low[:2], high[:2], strict=True))
        half = tuple((hi - lo) / 2 for lo, hi in zip(low[:2], high[:2], strict=True))
        return cls(center, half, float(low[2]), float(high[2]))


def _segment(start: np.ndarray, end: np.ndarray, frames: int) -> np.ndarray:
    """frames points from just after start to end, evenly spaced."""
    steps = np.arange(1, frames + 1)[:, None] / frames
    return start + (end - start) * steps


def _at_height(xy: np.ndarray, z: float) -> np.ndarray:
    return np.array([xy[0], xy[1], z])


def change_pace(start: np.ndarray, path: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The same path from ``start`` on another clock: a hold of 3-8 frames at a random moment, and
    after it a speed 1.5-2x faster or slower than before it; as many frames, the same end point.

    Recorded at a steady pace, the motion seen in the context frames predicts the next frames about
    as well as the commands do, and a model need not learn what holding still means.
    """
    frames = len(path)
    hold = int(rng.integers(3, min(8, frames - 2) + 1))
    at = int(rng.integers(1, frames - hold))
    change = rng.uniform(1.5, 2.0)
    pace = np.ones(frames)
    pace[at + hold:] = change if rng.random() < 0.5 else 1.0 / change
    pace[at:at + hold] = 0.0
    progress = np.cumsum(pace) / pace.sum()
    return along_path(np.concatenate([start[None], path]), progress)


def add_stops(path: np.ndarray, rng: np.random.Generator, max_stops: int = 3, hold: tuple[int, int] = (5, 20)
              ) -> np.ndarray:
    """``path`` with 1-``max_stops`` stops: at random moments the tool holds where it is for ``hold``
    frames (inclusive range), then goes on as before. The motion grows by the holds.

    The holds of ``change_pace`` are short and inside a fixed duration; these are long enough that the
    frames of a window are all still, so that a model sees that a held command holds the scene.
    """
    count = int(rng.integers(1, max_stops + 1))
    moments = np.sort(rng.choice(np.arange(1, len(path)), size=min(count, len(path) - 1), replace=False))
    pieces, previous = [], 0
    for at in moments:
        pieces += [path[previous:at], np.repeat(path[at - 1:at], int(rng.integers(hold[0], hold[1] + 1)), axis=0)]
        previous = at
    return np.concatenate([*pieces, path[previous:]])


def along_path(knots: np.ndarray, progress: np.ndarray) -> np.ndarray:
    """Points at fractions ``progress`` of the polyline ``knots``' length, so uneven steps keep their shape."""
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(knots, axis=0), axis=1))])
    targets = progress * along[-1]
    return np.column_stack([np.interp(targets, along, knots[:, axis]) for axis in range(knots.shape[1])])


def limit_speed(start: np.ndarray, path: np.ndarray, max_step: float) -> np.ndarray:
    """``path`` from ``start`` with every step longer than ``max_step`` split into equal ones: the same
    points in the same order, slower where it was too fast, never faster."""
    knots = np.concatenate([np.asarray(start, np.float64)[None], path])
    pieces = []
    for a, b in zip(knots[:-1], knots[1:], strict=True):
        splits = max(1, int(np.ceil(np.linalg.norm(b - a) / max_step - 1e-9)))
        pieces.append(_segment(a, b, splits))
    return np.concatenate(pieces) if pieces else np.zeros((0, knots.shape[1]))


def plan_motion(kind: str, rng: np.random.Generator, box: PushBox, pace_change: bool = False, hover_wait: int = 0,
                rate_hz: float = 10.0, stops: bool = False) -> np.ndarray:
    """(F + hover_wait, 3) commanded positions, F 3-5 s of frames at ``rate_hz``, of one motion in ``box``;
    the first is its hover point.

    ``pace_change``: the contact part holds still for a while and changes speed (``change_pace``).
    ``hover_wait``: frames the tool waits at the hover point before it descends. Without waits every
    recording starts with the descent, so its first frames alone tell a model that the arm is about
    to go down, and the commands that say so are never needed. ``stops``: the contact part stops and
    restarts (``add_stops``; after any pace change), so the motion is longer than F.
    """
    frames = int(rng.integers(int(3 * rate_hz), int(5 * rate_hz) + 1))
    descend, lift = max(4, frames // 6), max(3, frames // 8)
    contact = frames - 1 - descend - lift
    center, half = np.asarray(box.center), np.asarray(box.half)
    if kind == "push":
        first = center + rng.uniform(-0.75, 0.75, size=2) * half
        direction = rng.normal(size=2)
        direction /= np.linalg.norm(direction)
        last = np.clip(first + direction * rng.uniform(0.1, 0.25), center - 0.85 * half, center + 0.85 * half)
        contact_xy = _segment(first, last, contact)
    elif kind == "sweep":
        # A point on the border of the box, then a random walk biased towards the middle.
        along = rng.uniform(-0.8, 0.8)
        side = [(1.0, along), (-1.0, along), (along, 1.0), (along, -1.0)][int(rng.integers(4))]
        first = center + 0.9 * (np.array(side) * half)
        points = [first]
        for i in range(contact):
            to_middle = center - points[-1]
            step = to_middle / (contact - i) * rng.uniform(0.6, 1.2) + rng.normal(scale=0.012, size=2)
            points.append(np.clip(points[-1] + step, center - half, center + half))
        contact_xy = np.array(points[1:])
    else:
        raise ValueError(f"unknown motion {kind!r}; choose from {MOTIONS}")
    if pace_change:
        contact_xy = change_pace(first, contact_xy, rng)
    if stops:
        contact_xy = add_stops(contact_xy, rng)
        contact = len(contact_xy)
    hover = _at_height(first, box.hover_height)
    down = _at_height(first, box.push_height)
    contact_path = np.column_stack([contact_xy, np.full(contact, box.push_height)])
    rise = box.lift_to - box.push_height
    return np.concatenate([
        np.repeat(hover[None], 1 + hover_wait, axis=0),
        _segment(hover, down, descend),
        contact_path,
        _segment(contact_path[-1], contact_path[-1] + np.array([0.0, 0.0, rise]), lift),
    ])
