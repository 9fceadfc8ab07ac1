"""Time series of poses, joint positions and transform trees, sampled at grid times.

The converter and the node's context buffer both read state and action through
these, so training and serving resample the same way:

* a grid time between two samples no more than ``bridge_ns`` apart is
  interpolated: positions and joint values linearly, orientations by slerp;
* a grid time within ``tolerance_ns`` of a sample at either end of the stream
  takes that sample;
* anything else is a gap, reported per grid time (the converter splits there,
  the node names it).

A transform tree composes the chain between two frames from dynamic edges
(``/tf``, each interpolated at the grid time) and static ones (``/tf_static``).
Written here because tf2's buffer is C++ behind rclpy and does not exist in a
converter that runs without ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vidpred_ros.errors import InputError


@dataclass(frozen=True)
class Window:
    """How far a sample may be used: ``tolerance_ns`` from an end, ``bridge_ns`` between two samples."""

    tolerance_ns: int
    bridge_ns: int


def _bracket(stamps: np.ndarray, grid: np.ndarray, window: Window) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices (left, right), interpolation weights and validity of each grid time. stamps sorted."""
    count = stamps.size
    if count == 0:
        zeros = np.zeros(grid.shape, dtype=np.int64)
        return np.stack([zeros, zeros]), np.zeros(grid.shape), np.zeros(grid.shape, dtype=bool)
    right = np.clip(np.searchsorted(stamps, grid, side="left"), 0, count - 1)
    left = np.clip(right - 1, 0, count - 1)
    exact = stamps[right] == grid
    left = np.where(exact, right, left)
    t0, t1 = stamps[left], stamps[right]
    inside = (t0 <= grid) & (grid <= t1)
    span = t1 - t0
    weight = np.where(inside & (span > 0), (grid - t0) / np.maximum(span, 1), 0.0)
    bridged = inside & (span <= window.bridge_ns)
    # Beyond either end (or across a long gap): the nearest sample, if within tolerance.
    near_left = np.abs(grid - t0) <= window.tolerance_ns
    near_right = np.abs(t1 - grid) <= window.tolerance_ns
    use_left = ~bridged & near_left & (~near_right | (np.abs(grid - t0) <= np.abs(t1 - grid)))
    use_right = ~bridged & ~use_left & near_right
    weight = np.where(use_left, 0.0, np.where(use_right, 1.0, weight))
    valid = bridged | use_left | use_right
    return np.stack([left, right]), weight, valid


def slerp(q0: np.ndarray, q1: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions x, y, z, w interpolated along the shorter arc; weight 0 gives q0 exactly."""
    q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    angle = np.arccos(dot)
    w = np.asarray(weight, dtype=np.float64)[..., None]
    small = angle < 1e-6
    sin = np.where(small, 1.0, np.sin(angle))
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * angle) / sin)
    b = np.where(small, w, np.sin(w * angle) / sin)
    out = a * q0 + b * q1
    out = np.where(w == 0.0, q0, out)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def _normalised_quaternions(quaternions: np.ndarray, what: str) -> np.ndarray:
    q = np.asarray(quaternions, dtype=np.float64).reshape(-1, 4)
    norms = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(norms < 1e-6):
        bad = int(np.flatnonzero(~np.isfinite(q).all(axis=1) | (norms[:, 0] < 1e-6))[0])
        raise InputError(f"{what}: orientation {q[bad].tolist()} is not a rotation (zero or non-finite quaternion)")
    return q / norms


class PoseTrack:
    """Stamped positions (3) and orientations (quaternion x, y, z, w)."""

    def __init__(self, stamps: np.ndarray, positions: np.ndarray, quaternions: np.ndarray, what: str):
        order = np.argsort(np.asarray(stamps, dtype=np.int64), kind="stable")
        self.stamps = np.asarray(stamps, dtype=np.int64)[order]
        self.positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)[order]
        self.quaternions = _normalised_quaternions(quaternions, what)[order]
        if not np.all(np.isfinite(self.positions)):
            raise InputError(f"{what}: a position is not finite")
        self.what = what

    def sample(self, grid: np.ndarray, window: Window) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions (T, 3), quaternions (T, 4) at the grid times, and which are valid (T,)."""
        (left, right), weight, valid = _bracket(self.stamps, np.asarray(grid, dtype=np.int64), window)
        positions = self.positions[left] + weight[:, None] * (self.positions[right] - self.positions[left])
        return positions, slerp(self.quaternions[left], self.quaternions[right], weight), valid


class VectorTrack:
    """Stamped vectors (e.g. joint positions), interpolated linearly."""

    def __init__(self, stamps: np.ndarray, values: np.ndarray, what: str):
        order = np.argsort(np.asarray(stamps, dtype=np.int64), kind="stable")
        self.stamps = np.asarray(stamps, dtype=np.int64)[order]
        values = np.asarray(values, dtype=np.float64)
        self.values = values.reshape(len(self.stamps), -1)[order]
        if not np.all(np.isfinite(self.values)):
            raise InputError(f"{what}: a value is not finite")
        self.what = what

    def sample(self, grid: np.ndarray, window: Window) -> tuple[np.ndarray, np.ndarray]:
        (left, right), weight, valid = _bracket(self.stamps, np.asarray(grid, dtype=np.int64), window)
        return self.values[left] + weight[:, None] * (self.values[right] - self.values[left]), valid


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions x, y, z, w."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(..., 3) vectors rotated by (..., 4) unit quaternions."""
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


class TransformTree:
    """Edges parent -> child from /tf (dynamic, interpolated) and /tf_static (fixed)."""

    def __init__(self) -> None:
        self.dynamic: dict[tuple[str, str], PoseTrack] = {}
        self.static: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}

    def set_static(self, parent: str, child: str, position: np.ndarray, quaternion: np.ndarray) -> None:
        q = _normalised_quaternions(quaternion, f"static transform {parent} -> {child}")[0]
        self.static[(parent, child)] = (np.asarray(position, dtype=np.float64), q)

    def set_dynamic(self, parent: str, child: str, track: PoseTrack) -> None:
        self.dynamic[(parent, child)] = track

    def chain(self, parent: str, child: str) -> list[tuple[str, str]]:
        """The edges from ``parent`` down to ``child``; InputError naming the frames if there is none."""
        up = {c: p for p, c in [*self.dynamic, *self.static]}
        path, frame = [], child
        while frame != parent:
            if frame not in up:
                known = sorted({f for edge in [*self.dynamic, *self.static] for f in edge})
                raise InputError(f"no transform chain from {parent!r} to {child!r} (stopped at {frame!r}); "
                                 f"frames in the tree: {known}")
            path.append((up[frame], frame))
            frame = up[frame]
            if len(path) > 64:
                raise InputError(f"the transform tree has a cycle through {frame!r}")
        return path[::-1]

    def ancestors(self, frame: str) -> list[str]:
        """``frame``, its parent, its parent's parent, ... up to a root."""
        up = {c: p for p, c in [*self.dynamic, *self.static]}
        out = [frame]
        while out[-1] in up and len(out) <= 64:
            out.append(up[out[-1]])
        return out

    def frames(self) -> list[str]:
        return sorted({f for edge in [*self.dynamic, *self.static] for f in edge})

    def between(self, target: str, source: str, grid: np.ndarray,
                window: Window) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pose of frame ``source`` in frame ``target`` at each grid time, through their nearest common
        ancestor (static and dynamic edges); InputError naming both frames if they share none."""
        common = next((f for f in self.ancestors(source) if f in set(self.ancestors(target))), None)
        if common is None:
            raise InputError(f"no transform between frames {target!r} and {source!r} in /tf and /tf_static "
                             f"(frames there: {self.frames() or 'none'})")
        p_source, q_source, ok_source = self.sample(common, source, grid, window)
        p_target, q_target, ok_target = self.sample(common, target, grid, window)
        inverse = q_target * np.array([-1.0, -1.0, -1.0, 1.0])
        return (rotate(inverse, p_source - p_target), quaternion_multiply(inverse, q_source),
                ok_source & ok_target)

    def sample(self, parent: str, child: str, grid: np.ndarray,
               window: Window) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pose of ``child`` in ``parent`` at each grid time: positions, quaternions, validity."""
        grid = np.asarray(grid, dtype=np.int64)
        position = np.zeros((grid.size, 3))
        rotation = np.tile([0.0, 0.0, 0.0, 1.0], (grid.size, 1))
        valid = np.ones(grid.size, dtype=bool)
        for edge in self.chain(parent, child):
            if edge in self.static:
                p, q = self.static[edge]
                p, q = np.broadcast_to(p, position.shape), np.broadcast_to(q, rotation.shape)
            else:
                p, q, ok = self.dynamic[edge].sample(grid, window)
                valid &= ok
            position = position + rotate(rotation, p)
            rotation = quaternion_multiply(rotation, q)
        return position, rotation, valid
