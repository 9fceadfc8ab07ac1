"""The live context: the last K frames, states and actions, sampled at the model's training rate.

Camera images are preprocessed on arrival (the converter's crop and resize, so
the node sees what training saw) and kept for a short history with their header
stamps; state and action messages go into the robot mapping's streams
(``data.streams``), the converter's own resampling. A context is a grid of K
times 100 ms apart (at 10 Hz) ending at an image: images nearest within the
sync tolerance, states and actions interpolated. It ends at the newest image for
which everything is there (the newest may have arrived before its pose; a
dropped camera frame leaves an older one), and names what is missing otherwise.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from vidpred_ros.data.preprocess import crop_and_resize
from vidpred_ros.data.robot import RobotMapping
from vidpred_ros.data.streams import RobotStreams
from vidpred_ros.data.sync import nearest
from vidpred_ros.data.tracks import Window
from vidpred_ros.data.vectors import next_state_actions
from vidpred_ros.errors import InputError

#: How many of the newest images are tried as the context's last frame.
ANCHORS_TRIED = 8


@dataclass
class Context:
    frames: np.ndarray        # (K, S, S, 3) uint8, preprocessed
    states: np.ndarray        # (K, D) float32
    actions: np.ndarray       # (K-1, A) float32, the actions between the context frames
    stamp_ns: int             # of the newest context frame
    sync_error_ms: float      # the worst image's distance from its grid time
    camera_size: tuple[int, int]  # (width, height) of the camera images before preprocessing


class ContextBuffer:
    """Thread-compatible history of preprocessed images and robot streams (callers hold a lock)."""

    def __init__(self, mapping: RobotMapping, context_frames: int, image_size: int, period_ns: int, window: Window,
                 history_s: float = 3.0, max_camera_hz: float = 100.0):
        self.context_frames, self.image_size = context_frames, image_size
        self.period_ns, self.window = period_ns, window
        self.images: deque[tuple[int, np.ndarray]] = deque(maxlen=int(history_s * max_camera_hz))
        self.camera_size = (0, 0)
        self.streams = RobotStreams(mapping, history_ns=round(history_s * 1e9))

    def add_image(self, stamp_ns: int, rgb: np.ndarray) -> None:
        self.images.append((stamp_ns, crop_and_resize(rgb, self.image_size)))
        self.camera_size = (int(rgb.shape[1]), int(rgb.shape[0]))

    def context(self, now_ns: int, max_age_ns: int) -> Context:
        """The newest complete context; InputError says what is missing or stale."""
        state = self.streams.mapping.state
        if not self.images or self.streams.count(state) == 0:
            raise InputError(f"no context yet: received {len(self.images)} image(s) and "
                             f"{self.streams.count(state)} state message(s) ({state.describe()}); "
                             f"is the camera publishing and the robot mapping right?")
        ordered = sorted(self.images, key=lambda item: item[0])
        stamps = np.array([s for s, _ in ordered], dtype=np.int64)
        fresh = stamps[stamps >= now_ns - max_age_ns][::-1][:ANCHORS_TRIED]
        if fresh.size == 0:
            raise InputError(f"context is stale: the newest image is {(now_ns - stamps[-1]) / 1e9:.2f} s old "
                             f"(limit {max_age_ns / 1e9:.2f} s)")
        k, tolerance = self.context_frames, self.window.tolerance_ns
        problem = ""
        for anchor in fresh:
            grid = anchor - self.period_ns * np.arange(k - 1, -1, -1, dtype=np.int64)
            where = lambda mask: ", ".join(f"{(g - anchor) / 1e6:+.0f} ms" for g in grid[mask])  # noqa: E731
            index, error = nearest(stamps, grid)
            states, state_ok = self.streams.states(grid, self.window)
            actions, action_ok = self.streams.actions(grid[:-1], self.window, self.period_ns)
            if np.any(error > tolerance):
                problem = f"no image within {tolerance / 1e6:.0f} ms of context time(s) {where(error > tolerance)}"
            elif not state_ok.all():
                problem = (f"no state ({state.describe()}) at context time(s) {where(~state_ok)}: a gap longer than "
                           f"{self.window.bridge_ns / 1e6:.0f} ms, or no message yet")
            elif not action_ok.all():
                problem = (f"no action ({self.streams.mapping.action.describe()}) at context time(s) "
                           f"{where(np.append(~action_ok, False))}")
            else:
                return Context(np.stack([ordered[i][1] for i in index]), states, actions, int(anchor),
                               float(error.max()) / 1e6, self.camera_size)
        raise InputError(f"{problem} (relative to the newest usable image; tried the {fresh.size} newest)")


def explicit_context(images: list[np.ndarray], stamps_ns: list[int], states: np.ndarray, actions: np.ndarray | None,
                     image_size: int, period_ns: int, tolerance_ns: int, now_ns: int, max_age_ns: int) -> Context:
    """A context a request brings itself: K camera images (oldest first) with their stamps, K states and
    K-1 actions (None: the next measured state). Refused, naming the problem, unless the images share
    one size at least the model's, the stamps step at the training rate, and the newest is fresh."""
    k = len(images)
    states = np.asarray(states, dtype=np.float32)
    if len(stamps_ns) != k or len(states) != k:
        raise InputError(f"an explicit context needs as many stamps and states as images, got {k} images, "
                         f"{len(stamps_ns)} stamps and {len(states)} states")
    sizes = {image.shape[:2] for image in images}
    if len(sizes) != 1:
        raise InputError(f"the context images differ in size: {sorted(f'{w}x{h}' for h, w in sizes)}")
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    steps = np.diff(stamps)
    if np.any(np.abs(steps - period_ns) > tolerance_ns):
        raise InputError(f"the context images must be {period_ns / 1e6:.0f} ms apart (the training rate), within "
                         f"{tolerance_ns / 1e6:.0f} ms; they are {(steps / 1e6).round(1).tolist()} ms apart")
    age = now_ns - int(stamps[-1])
    if age > max_age_ns or age < -tolerance_ns:
        when = f"{age / 1e9:.2f} s old" if age > 0 else f"{-age / 1e9:.2f} s in the future"
        raise InputError(f"the newest context image is {when} (limit {max_age_ns / 1e9:.2f} s old): a context "
                         f"must be current")
    frames = np.stack([crop_and_resize(image, image_size) for image in images])
    actions = next_state_actions(states) if actions is None else np.asarray(actions, np.float32).reshape(k - 1, -1)
    height, width = next(iter(sizes))
    return Context(frames, states, actions, int(stamps[-1]), 0.0, (int(width), int(height)))
