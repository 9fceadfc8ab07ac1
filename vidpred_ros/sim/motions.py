"""The paper's two motion types as 10 Hz commanded tool positions (appendix A).

A random push goes from a random point to another in a straight line; a sweep
starts on the bin's border and meanders towards the middle. The recorded part
lasts 3-5 s: it starts with the tool hovering over its start point, already in
view as in the paper's sequences, descends, pushes and lifts. The approach from
out of view happens before it and is not recorded.
"""

from __future__ import annotations

import numpy as np

from vidpred_ros.sim.scene import (
    FRAME_RATE_HZ,
    HOVER_HEIGHT,
    PUSH_HEIGHT,
    TRAY_CENTER,
    TRAY_INNER_HALF,
)

MOTIONS = ("push", "sweep")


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
    knots = np.concatenate([start[None], path])
    # Distance along the polyline, so a sweep's uneven steps keep their shape.
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(knots, axis=0), axis=1))])
    targets = progress * along[-1]
    return np.column_stack([np.interp(targets, along, knots[:, axis]) for axis in range(knots.shape[1])])


def plan_motion(kind: str, rng: np.random.Generator, pace_change: bool = False, hover_wait: int = 0) -> np.ndarray:
    """(F + hover_wait, 3) commanded positions, F in [30, 50], of one recorded motion; the first is its
    hover point.

    ``pace_change``: the contact part holds still for a while and changes speed (``change_pace``).
    ``hover_wait``: frames the tool waits at the hover point before it descends. Without waits every
    recording starts with the descent, so its first frames alone tell a model that the arm is about
    to go down, and the commands that say so are never needed.
    """
    frames = int(rng.integers(int(3 * FRAME_RATE_HZ), int(5 * FRAME_RATE_HZ) + 1))
    descend, lift = max(4, frames // 6), max(3, frames // 8)
    contact = frames - 1 - descend - lift
    half = TRAY_INNER_HALF
    if kind == "push":
        first = TRAY_CENTER + rng.uniform(-0.75, 0.75, size=2) * half
        direction = rng.normal(size=2)
        direction /= np.linalg.norm(direction)
        last = np.clip(first + direction * rng.uniform(0.1, 0.25), TRAY_CENTER - 0.85 * half,
                       TRAY_CENTER + 0.85 * half)
        contact_xy = _segment(first, last, contact)
    elif kind == "sweep":
        # A point on the border of the bin, then a random walk biased towards the middle.
        along = rng.uniform(-0.8, 0.8) * half
        first = TRAY_CENTER + 0.9 * np.array([(half, along), (-half, along), (along, half),
                                              (along, -half)][int(rng.integers(4))])
        points = [first]
        for i in range(contact):
            to_middle = TRAY_CENTER - points[-1]
            step = to_middle / (contact - i) * rng.uniform(0.6, 1.2) + rng.normal(scale=0.012, size=2)
            points.append(np.clip(points[-1] + step, TRAY_CENTER - half, TRAY_CENTER + half))
        contact_xy = np.array(points[1:])
    else:
        raise ValueError(f"unknown motion {kind!r}; choose from {MOTIONS}")
    if pace_change:
        contact_xy = change_pace(first, contact_xy, rng)
    hover = _at_height(first, HOVER_HEIGHT)
    down = _at_height(first, PUSH_HEIGHT)
    contact_path = np.column_stack([contact_xy, np.full(contact, PUSH_HEIGHT)])
    return np.concatenate([
        np.repeat(hover[None], 1 + hover_wait, axis=0),
        _segment(hover, down, descend),
        contact_path,
        _segment(contact_path[-1], contact_path[-1] + np.array([0.0, 0.0, HOVER_HEIGHT]), lift),
    ])
