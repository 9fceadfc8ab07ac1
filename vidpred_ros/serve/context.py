"""The live context: the last K frames and states, sampled at the model's training rate.

Camera images are preprocessed on arrival (the converter's crop and resize, so
the node sees what training saw) and kept for a short history with their header
stamps, as are measured and commanded poses. A context is taken at the newest
image and reaches back in steps of the training period (100 ms at 10 Hz), each
stream's nearest message within the sync tolerance, so a 30 Hz camera still
gives context frames 100 ms apart.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from vidpred_ros.data.preprocess import crop_and_resize
from vidpred_ros.data.sync import nearest
from vidpred_ros.data.vectors import next_state_actions
from vidpred_ros.errors import InputError


@dataclass
class Context:
    frames: np.ndarray        # (K, S, S, 3) uint8, preprocessed
    states: np.ndarray        # (K, D) float32
    actions: np.ndarray       # (K-1, A) float32, commanded poses between the context frames
    stamp_ns: int             # of the newest context frame
    sync_error_ms: float      # the worst stream's distance from its grid point
    camera_size: tuple[int, int]  # (width, height) of the camera images before preprocessing


class ContextBuffer:
    """Thread-compatible history of preprocessed images and pose vectors (callers hold a lock)."""

    def __init__(self, context_frames: int, image_size: int, period_ns: int, tolerance_ns: int,
                 history_s: float = 3.0, max_rate_hz: float = 100.0):
        self.context_frames, self.image_size = context_frames, image_size
        self.period_ns, self.tolerance_ns = period_ns, tolerance_ns
        length = int(history_s * max_rate_hz)
        self.images: deque[tuple[int, np.ndarray]] = deque(maxlen=length)
        self.camera_size = (0, 0)
        self.states: deque[tuple[int, np.ndarray]] = deque(maxlen=length)
        self.commands: deque[tuple[int, np.ndarray]] = deque(maxlen=length)

    def add_image(self, stamp_ns: int, rgb: np.ndarray) -> None:
        self.images.append((stamp_ns, crop_and_resize(rgb, self.image_size)))
        self.camera_size = (int(rgb.shape[1]), int(rgb.shape[0]))

    def add_state(self, stamp_ns: int, vector: np.ndarray) -> None:
        self.states.append((stamp_ns, np.asarray(vector, dtype=np.float32)))

    def add_command(self, stamp_ns: int, vector: np.ndarray) -> None:
        self.commands.append((stamp_ns, np.asarray(vector, dtype=np.float32)))

    def context(self, now_ns: int, max_age_ns: int) -> Context:
        """The newest complete context; InputError says what is missing or stale."""
        k = self.context_frames
        if not self.images or not self.states:
            raise InputError(f"no context yet: received {len(self.images)} image(s) and {len(self.states)} "
                             f"pose(s); is the camera publishing and the pose topic remapped?")
        # The newest image that the pose stream has caught up with (poses may arrive just after it).
        newest_state = max(stamp for stamp, _ in self.states)
        covered = [stamp for stamp, _ in self.images if stamp <= newest_state + self.tolerance_ns]
        newest = max(covered) if covered else max(stamp for stamp, _ in self.images)
        age = now_ns - newest
        if age > max_age_ns:
            raise InputError(f"context is stale: the newest image is {age / 1e9:.2f} s old "
                             f"(limit {max_age_ns / 1e9:.2f} s)")
        grid = newest - self.period_ns * np.arange(k - 1, -1, -1, dtype=np.int64)
        picks, worst = {}, 0
        for name, stream in (("image", self.images), ("state", self.states)):
            stamps = np.array(sorted(s for s, _ in stream), dtype=np.int64)
            index, error = nearest(stamps, grid)
            if np.any(error > self.tolerance_ns):
                missing = [f"{(g - newest) / 1e6:+.0f} ms" for g, e in zip(grid, error) if e > self.tolerance_ns]
                raise InputError(f"no {name} within {self.tolerance_ns / 1e6:.0f} ms of context time(s) "
                                 f"{', '.join(missing)} (relative to the newest image)")
            ordered = sorted(stream, key=lambda item: item[0])
            picks[name] = [ordered[i][1] for i in index]
            worst = max(worst, int(error.max()))
        states = np.stack(picks["state"])
        actions = self._context_actions(grid, states)
        return Context(np.stack(picks["image"]), states, actions, int(newest), worst / 1e6, self.camera_size)

    def _context_actions(self, grid: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Commanded poses at the first K-1 grid times; without a command stream, the next measured pose."""
        if self.commands:
            stamps = np.array(sorted(s for s, _ in self.commands), dtype=np.int64)
            index, error = nearest(stamps, grid[:-1])
            if np.all(error <= self.tolerance_ns):
                ordered = sorted(self.commands, key=lambda item: item[0])
                return np.stack([ordered[i][1] for i in index]) if len(index) else states[:0]
        return next_state_actions(states)
