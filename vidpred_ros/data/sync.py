"""Time synchronisation of independent streams onto the model's fixed rate.

Each stream (images, states, actions) is a sorted array of header stamps. A
grid at the training rate (10 Hz by default) is laid from the first image of a
segment (or at the segment's start); each grid point takes, from every stream, the message nearest to it
if within a tolerance. Grid points where a stream has nothing close enough are
gaps: the segment is split there, and runs shorter than the minimum are
dropped. The converter and the node's context buffer both use this.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SyncedRun:
    """Consecutive grid points where every stream had a message within tolerance."""

    grid_ns: np.ndarray                 # (T,) int64
    indices: dict[str, np.ndarray]      # stream -> (T,) index into that stream
    errors_ns: dict[str, np.ndarray]    # stream -> (T,) |stamp - grid|

    def slice(self, begin: int, stop: int) -> "SyncedRun":
        return SyncedRun(self.grid_ns[begin:stop], {n: i[begin:stop] for n, i in self.indices.items()},
                         {n: e[begin:stop] for n, e in self.errors_ns.items()})

    def error_summary_ms(self) -> dict[str, dict[str, float]]:
        return {name: {"mean": float(err.mean() / 1e6), "max": float(err.max() / 1e6)}
                for name, err in self.errors_ns.items()}


def nearest(stamps: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest stamp to each target and its absolute distance (ns). stamps sorted."""
    if stamps.size == 0:
        return np.full(targets.shape, -1), np.full(targets.shape, np.iinfo(np.int64).max)
    right = np.clip(np.searchsorted(stamps, targets), 0, stamps.size - 1)
    left = np.clip(right - 1, 0, stamps.size - 1)
    take_left = np.abs(targets - stamps[left]) <= np.abs(stamps[right] - targets)
    index = np.where(take_left, left, right)
    return index, np.abs(stamps[index] - targets)


def synchronise(streams: dict[str, np.ndarray], start_ns: int, end_ns: int, period_ns: int,
                tolerance_ns: int, anchor: str, min_length: int) -> tuple[list[SyncedRun], int]:
    """Runs of complete grid points in [start_ns, end_ns]; also how many grid points were dropped."""
    anchor_stamps = streams[anchor]
    inside = anchor_stamps[(anchor_stamps >= start_ns - tolerance_ns) & (anchor_stamps <= end_ns + tolerance_ns)]
    if inside.size == 0:
        return [], 0
    # The grid starts at the segment's start when the anchor stream has a message there, else at its first.
    first = start_ns if abs(int(inside[0]) - start_ns) <= tolerance_ns else int(inside[0])
    last = min(end_ns, int(inside[-1]))
    grid = np.arange(first, last + tolerance_ns + 1, period_ns, dtype=np.int64)
    indices, errors = {}, {}
    complete = np.ones(grid.shape, dtype=bool)
    for name, stamps in streams.items():
        indices[name], errors[name] = nearest(stamps, grid)
        complete &= errors[name] <= tolerance_ns
    runs, dropped = [], int((~complete).sum())
    # Split at incomplete grid points into maximal runs of complete ones.
    edges = np.flatnonzero(np.diff(np.concatenate([[0], complete.astype(np.int8), [0]])))
    for begin, stop in zip(edges[::2], edges[1::2]):
        if stop - begin < min_length:
            dropped += int(stop - begin)
            continue
        runs.append(SyncedRun(grid, indices, errors).slice(begin, stop))
    return runs, dropped
