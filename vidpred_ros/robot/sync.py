"""Time synchronisation onto the model's fixed rate, shared by the converter and the node.

A grid at the training rate (10 Hz by default) is laid from an image of the
camera stream. Images are taken nearest to each grid time within a tolerance
(an image cannot be interpolated); state and action vectors are sampled at the
grid times from their streams (``robot.streams``: interpolated across short
gaps). Grid points where any stream has nothing usable are gaps: the converter
splits there (runs shorter than the minimum are dropped), the node names them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vidpred_ros.options import option


def tolerance_option() -> Any:
    return option(0.03, "max distance in seconds of an image (or a pose beyond its stream's ends) from its grid "
                        "time", above=0.0)


def bridge_option() -> Any:
    return option(0.2, "longest gap in seconds between two poses (or joint states) bridged by interpolation",
                  above=0.0)


def nearest(stamps: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest stamp to each target and its absolute distance (ns). stamps sorted."""
    if stamps.size == 0:
        return np.full(targets.shape, -1), np.full(targets.shape, np.iinfo(np.int64).max)
    right = np.clip(np.searchsorted(stamps, targets), 0, stamps.size - 1)
    left = np.clip(right - 1, 0, stamps.size - 1)
    take_left = np.abs(targets - stamps[left]) <= np.abs(stamps[right] - targets)
    index = np.where(take_left, left, right)
    return index, np.abs(stamps[index] - targets)


def grid(anchor_stamps: np.ndarray, start_ns: int, end_ns: int, period_ns: int, tolerance_ns: int,
         start_within_ns: int | None = None) -> np.ndarray:
    """Grid times over [start_ns, end_ns]; empty when the anchor stream has no message in it (or within
    ``tolerance_ns`` of it). They start at ``start_ns`` when an anchor message lies within
    ``start_within_ns`` of it (default ``tolerance_ns``), else at the anchor message nearest it.

    A push marker stamped on the robot's clock starts the grid on the commands' timeline; one stamped
    by another node's clock falls anywhere between two frames, and a grid laid from it half a period
    off the frames would lose every frame that jitters past the tolerance, so the grid moves onto them.
    """
    inside = anchor_stamps[(anchor_stamps >= start_ns - tolerance_ns) & (anchor_stamps <= end_ns + tolerance_ns)]
    if inside.size == 0:
        return np.zeros(0, dtype=np.int64)
    index, distance = nearest(inside, np.array([start_ns], dtype=np.int64))
    within = tolerance_ns if start_within_ns is None else start_within_ns
    first = start_ns if distance[0] <= within else int(inside[index[0]])
    last = min(end_ns, int(inside[-1]))
    return np.arange(first, last + tolerance_ns + 1, period_ns, dtype=np.int64)


@dataclass
class Run:
    """Consecutive complete grid points: ``begin:stop`` into the grid."""

    begin: int
    stop: int

    def __len__(self) -> int:
        return self.stop - self.begin


def complete_runs(complete: np.ndarray, min_length: int) -> tuple[list[Run], int]:
    """Maximal runs of complete grid points of at least ``min_length``; also how many points were dropped."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], complete.astype(np.int8), [0]])))
    runs, dropped = [], int((~complete).sum())
    for begin, stop in zip(edges[::2], edges[1::2], strict=True):
        if stop - begin < min_length:
            dropped += int(stop - begin)
        else:
            runs.append(Run(int(begin), int(stop)))
    return runs, dropped


def error_summary_ms(errors_ns: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Mean and max distance of each stream's nearest message from the grid times, in ms."""
    return {name: {"mean": float(err.mean() / 1e6), "max": float(err.max() / 1e6)} for name, err in errors_ns.items()}
