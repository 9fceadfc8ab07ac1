"""The state and action streams of a robot mapping, kept with their stamps and sampled at grid times.

Shared by the converter (fed every message of a bag) and the predictor node
(fed live messages, with a bounded history), so both turn the same messages
into the same vectors at the same times: poses interpolated (linear position,
slerp orientation), transform chains composed, joints picked by name, and the
"next state" action derived the same way (``robot.vectors.next_state_actions``).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from vidpred_ros.errors import InputError
from vidpred_ros.robot.mapping import TF_TOPICS, TF_TYPE, RobotMapping, StreamSpec
from vidpred_ros.robot.messages import (
    joint_positions,
    pose_to_arrays,
    stamp_to_ns,
    tf_transforms,
)
from vidpred_ros.robot.tracks import (
    PoseTrack,
    TransformTree,
    VectorTrack,
    Window,
    quaternion_multiply,
    rotate,
)
from vidpred_ros.robot.vectors import next_state_actions, pose_to_vector, unit_quaternions


class _Samples:
    """Stamped rows of one stream; the oldest are dropped beyond ``history_ns`` (None keeps all)."""

    def __init__(self, history_ns: int | None):
        self.history_ns = history_ns
        self.rows: deque[tuple[int, np.ndarray]] = deque()
        self._arrays: tuple[np.ndarray, np.ndarray] | None = None

    def add(self, stamp_ns: int, row: np.ndarray) -> None:
        self.rows.append((stamp_ns, row))
        if self.history_ns is not None:
            while self.rows and self.rows[0][0] < stamp_ns - self.history_ns:
                self.rows.popleft()
        self._arrays = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self._arrays is None:
            stamps = np.array([s for s, _ in self.rows], dtype=np.int64)
            values = np.stack([r for _, r in self.rows]) if self.rows else np.zeros((0, 0))
            self._arrays = stamps, values
        return self._arrays

    def __len__(self) -> int:
        return len(self.rows)


def isolated_jumps(values: np.ndarray, factor: float = 50.0) -> np.ndarray:
    """Rows (of a series in recorded order) that a flipped bit made: they leave both neighbours by more than
    ``factor`` times the series' usual step while the neighbours agree with each other, and they lie far
    outside the series' own range (beyond its 1st to 99th percentile by that span again), so that a robot
    that really goes somewhere and back (out of view between pushes) is not one. A component's usual step
    is its median step, at least a thousandth of its typical magnitude (a stream at rest steps by 0)."""
    values = np.asarray(values, dtype=np.float64)
    bad = np.zeros(len(values), dtype=bool)
    if len(values) < 3:
        return bad
    steps = np.abs(np.diff(values, axis=0))
    floor = 1e-3 * np.maximum(1.0, np.median(np.abs(values), axis=0))
    scale = np.maximum(np.median(steps, axis=0), floor)
    left, right = steps[:-1], steps[1:]
    across = np.abs(values[2:] - values[:-2])
    spike = (left > factor * scale) & (right > factor * scale) & (across < 0.25 * np.minimum(left, right))
    low, high = np.percentile(values, [1, 99], axis=0)
    span = np.maximum(high - low, floor)
    outside = (values[1:-1] < low - span) | (values[1:-1] > high + span)
    bad[1:-1] = (spike & outside).any(axis=1)
    return bad


class RobotStreams:
    """Feed it messages by topic (``add``); sample state and action vectors at grid times."""

    def __init__(self, mapping: RobotMapping, history_ns: int | None = None, read_tf: bool = False):
        """``read_tf``: take /tf and /tf_static whatever the mapping (a bag's, to place poses in one frame)."""
        self.mapping, self.history_ns, self.read_tf = mapping, history_ns, read_tf
        self.samples: dict[str, _Samples] = {}
        self.tf_dynamic: dict[tuple[str, str], _Samples] = {}
        self.tree = TransformTree()
        #: The frame each pose stream is stamped in.
        self.frames: dict[str, str] = {}
        #: Messages left out, by topic and reason (``drop``).
        self.dropped: dict[str, dict[str, int]] = {}

    def drop(self, topic: str, reason: str, count: int = 1) -> None:
        reasons = self.dropped.setdefault(topic, {})
        reasons[reason] = reasons.get(reason, 0) + count

    def _usable(self, topic: str, row: np.ndarray, pose: bool) -> bool:
        """Finite values and, for a pose, a unit quaternion (within 1 %); else counted as dropped."""
        if not np.isfinite(row).all():
            self.drop(topic, "not finite")
            return False
        if pose and not unit_quaternions(row[3:7]):
            self.drop(topic, "not a unit quaternion")
            return False
        return True

    def drop_isolated_jumps(self) -> None:
        """Leave out the samples whose values or stamps jump far from both neighbours and back: what a
        flipped bit makes of a recorded value, which a bag without checksums (sqlite3) cannot tell."""
        for name, samples in [*self.samples.items(), *(("/tf", s) for s in self.tf_dynamic.values())]:
            stamps, rows = samples.arrays()
            bad = isolated_jumps(rows) | isolated_jumps(stamps[:, None].astype(np.float64))
            if bad.any():
                samples.rows = deque(row for row, keep in zip(samples.rows, ~bad, strict=True) if keep)
                samples._arrays = None
                self.drop(name, "an isolated jump (a corrupt value or stamp?)", int(bad.sum()))

    def topics(self) -> dict[str, str]:
        """Topic -> message type of every state and action stream the mapping reads (and /tf, /tf_static
        where a transform may be needed: a tf state, a pose frame the mapping names, ``read_tf``)."""
        out = {}
        specs = (self.mapping.state, self.mapping.action)
        if self.read_tf or any(spec.source == "tf" or spec.frame for spec in specs):
            out.update({topic: TF_TYPE for topic in TF_TOPICS})
        for spec in specs:
            if spec.topic:
                out[spec.topic] = spec.message_type
        return out

    def reference_frame(self) -> str | None:
        """The frame the vectors are in: the mapping's, else the state poses'; None for joints."""
        return self.mapping.reference_frame or self.frames.get(self.mapping.state.topic or "")

    def add(self, topic: str, msg) -> None:
        """One deserialised message (rosbags' or rclpy's class) of a topic in ``topics()``."""
        if topic in TF_TOPICS:
            for parent, child, stamp, position, quaternion in tf_transforms(msg):
                if not self._usable(topic, np.concatenate([position, quaternion]), pose=True):
                    continue
                if topic == "/tf_static":
                    self.tree.set_static(parent, child, position, quaternion)
                else:
                    self.tf_dynamic.setdefault((parent, child), _Samples(self.history_ns)).add(
                        stamp, np.concatenate([position, quaternion]))
            return
        stamp = stamp_to_ns(msg.header.stamp)
        source = next((spec.source for spec in (self.mapping.state, self.mapping.action) if spec.topic == topic), None)
        if source == "pose":
            self.add_pose(topic, stamp, *pose_to_arrays(msg), frame=msg.header.frame_id)
        elif source == "joints":
            try:
                self.add_values(topic, stamp, joint_positions(msg, self.mapping.state.joints))
            except InputError as error:
                raise InputError(f"{topic}: {error}") from None

    def add_pose(self, topic: str, stamp_ns: int, position: np.ndarray, quaternion: np.ndarray,
                 frame: str = "") -> None:
        """A pose of a pose stream (stamped in ``frame``; "" where unknown, e.g. from a simulator)."""
        if frame and self.frames.setdefault(topic, frame) != frame:
            raise InputError(f"{topic}: poses stamped in frame {frame!r} after {self.frames[topic]!r}: a stream "
                             f"must keep one frame")
        row = np.concatenate([position, quaternion]).astype(np.float64)
        if self._usable(topic, row, pose=True):
            self.samples.setdefault(topic, _Samples(self.history_ns)).add(stamp_ns, row)

    def add_values(self, topic: str, stamp_ns: int, values: np.ndarray) -> None:
        """Joint positions of a joint stream, in the mapping's order."""
        row = np.asarray(values, np.float64)
        if self._usable(topic, row, pose=False):
            self.samples.setdefault(topic, _Samples(self.history_ns)).add(stamp_ns, row)

    def count(self, spec: StreamSpec) -> int:
        if spec.source == "tf":
            return sum(len(s) for s in self.tf_dynamic.values()) + len(self.tree.static)
        return len(self.samples.get(spec.topic, ()))

    def stamps(self, spec: StreamSpec) -> np.ndarray:
        """Sorted stamps of a stream (a transform chain: of its dynamic edges, merged)."""
        if spec.source == "tf":
            parts = [self.tf_dynamic[e].arrays()[0] for e in self._chain(spec) if e in self.tf_dynamic]
            return np.sort(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)
        samples = self.samples.get(spec.topic)
        return np.sort(samples.arrays()[0]) if samples else np.zeros(0, dtype=np.int64)

    def _refresh_tree(self) -> None:
        for edge, samples in self.tf_dynamic.items():
            stamps, rows = samples.arrays()
            self.tree.set_dynamic(*edge, PoseTrack(stamps, rows[:, :3], rows[:, 3:], f"/tf {edge[0]} -> {edge[1]}"))

    def _chain(self, spec: StreamSpec) -> list[tuple[str, str]]:
        self._refresh_tree()
        return self.tree.chain(spec.parent, spec.child)

    def _in_reference_frame(self, spec: StreamSpec, grid: np.ndarray, window: Window, position: np.ndarray,
                            quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses of a pose stream moved from the frame they are stamped in into the vectors' frame."""
        frame, reference = self.frames.get(spec.topic), self.reference_frame()
        if not frame or not reference or frame == reference:
            return position, quaternion, np.ones(len(grid), dtype=bool)
        self._refresh_tree()
        try:
            p, q, valid = self.tree.between(reference, frame, grid, window)
        except InputError as error:
            raise InputError(f"{spec.topic} is stamped in frame {frame!r}, the vectors are in {reference!r} (the "
                             f"state's): {error}; give the mapping a state frame the poses share, or record "
                             f"/tf") from None
        return p + rotate(q, position), quaternion_multiply(q, quaternion), valid

    def _sample(self, spec: StreamSpec, grid: np.ndarray, window: Window) -> tuple[np.ndarray, np.ndarray]:
        if spec.source == "tf":
            self._chain(spec)
            position, quaternion, valid = self.tree.sample(spec.parent, spec.child, grid, window)
            return pose_to_vector(position, quaternion), valid
        samples = self.samples.get(spec.topic)
        if samples is None:
            return np.zeros((len(grid), len(self.mapping.state_fields)), np.float32), np.zeros(len(grid), bool)
        stamps, rows = samples.arrays()
        if spec.source == "pose":
            position, quaternion, valid = PoseTrack(stamps, rows[:, :3], rows[:, 3:], spec.topic).sample(grid, window)
            position, quaternion, placed = self._in_reference_frame(spec, grid, window, position, quaternion)
            return pose_to_vector(position, quaternion), valid & placed
        values, valid = VectorTrack(stamps, rows, spec.topic).sample(grid, window)
        return values.astype(np.float32), valid

    def states(self, grid: np.ndarray, window: Window) -> tuple[np.ndarray, np.ndarray]:
        """(T, D) float32 state vectors at the grid times, and which are valid."""
        return self._sample(self.mapping.state, grid, window)

    def actions(self, grid: np.ndarray, window: Window, period_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """(T, A) float32 action vectors at the grid times: the commanded stream, or the next state."""
        if self.mapping.action.source == "next_state":
            grid = np.asarray(grid, dtype=np.int64)
            states, valid = self.states(np.append(grid, grid[-1] + period_ns) if grid.size else grid, window)
            return next_state_actions(states), valid[1:] & valid[:-1]
        return self._sample(self.mapping.action, grid, window)
