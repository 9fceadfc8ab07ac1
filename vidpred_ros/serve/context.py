"""The live context: the last K frames, states and actions, sampled at the model's training rate.

Camera images are preprocessed on arrival (the converter's crop and resize, so
the node sees what training saw) and kept for a short history with their header
stamps; state and action messages go into the robot mapping's streams
(``robot.streams``), the converter's own resampling. A context is a grid of K
times 100 ms apart (at 10 Hz): images nearest within the sync tolerance, states
and actions interpolated. The grid ends at the newest image for which
everything is there (the newest may have arrived before its pose); where a
camera frame the grid needs was lost, the grid moves by up to the tolerance so
that the images that did arrive fit it (a 30 Hz camera missing the frame 100 ms
back still gives a context from the frames 67 or 133 ms back, each half that
off its grid time). Otherwise the error names what is missing, and how many
images arrive against how many the camera stamps.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from vidpred_ros.errors import InputError
from vidpred_ros.robot.mapping import RobotMapping
from vidpred_ros.robot.preprocess import crop_and_resize
from vidpred_ros.robot.streams import RobotStreams
from vidpred_ros.robot.sync import nearest
from vidpred_ros.robot.tracks import Window
from vidpred_ros.robot.vectors import next_state_actions

#: How many of the newest images are tried as the context's last frame.
ANCHORS_TRIED = 8
#: Seconds over which the received rate is measured, and how far before the newest stamp that window ends.
RATE_WINDOW_S, RATE_LAG_S = 2.0, 0.5


class RateMeter:
    """Messages received per second, beside the rate their stamps say the sender publishes at.

    A sender whose messages are lost in transport still stamps them at its own
    rate: the gaps between the stamps that arrive (over a longer history, for when
    few do) are whole multiples of its period. What arrived is counted by the
    messages' stamps, over a window that ends ``lag`` before the newest one, so a
    message the node takes late (a callback kept from the CPU for a moment, its
    queue holding the message meanwhile) counts as received, and only a lost one
    is missing; the sender's clock need not be the node's.
    """

    def __init__(self, window_s: float = RATE_WINDOW_S, history_s: float = 10.0, most: int = 1000,
                 lag_s: float = RATE_LAG_S):
        self.window_ns, self.history_ns = round(window_s * 1e9), round(history_s * 1e9)
        self.lag_ns = round(lag_s * 1e9)
        self.arrivals: deque[tuple[int, int]] = deque(maxlen=most)  # (received, stamp) ns

    def add(self, received_ns: int, stamp_ns: int) -> None:
        self.arrivals.append((received_ns, stamp_ns))

    def _since(self, start_ns: int) -> np.ndarray:
        return np.array([a for a in self.arrivals if a[0] > start_ns], dtype=np.int64).reshape(-1, 2)

    def received_hz(self, now_ns: int) -> float:
        """Messages per second that arrived, by their stamps, over the window ending ``lag`` before the newest
        stamp; 0 when nothing arrived in the last window."""
        if not len(self._since(now_ns - self.window_ns)):
            return 0.0
        stamps = np.unique(self._since(now_ns - self.history_ns)[:, 1])
        end = int(stamps[-1]) - self.lag_ns
        inside = np.count_nonzero((stamps > end - self.window_ns) & (stamps <= end))
        return inside / (self.window_ns / 1e9)

    def stamped_hz(self, now_ns: int, slack: float = 0.15) -> float | None:
        """The sender's rate by the stamps that arrived: the longest period of which the gaps between them are
        whole multiples, within ``slack`` of a period; else, for a jittery or now-and-then late sender, the
        longest of which 80 % of ten or more gaps are; else the median of the shorter gaps (one period apart,
        with jitter). Gaps far under most (a late frame, then one on time) say nothing of the period and are
        left out. None with fewer than three stamps."""
        gaps = np.diff(np.unique(self._since(now_ns - self.history_ns)[:, 1])).astype(np.float64)
        if gaps.size < 2:
            return None
        quartile = np.percentile(gaps, 25)
        gaps = gaps[gaps >= 0.3 * quartile]
        divisors = np.arange(1, 51)
        # Lost frames: the period divides every gap, the shortest too.
        period = self._longest_period(gaps, gaps.min() / divisors, slack, share=1.0)
        if period is None and gaps.size >= 10:
            # 80 % of the gaps fit: a late frame's gap (a frame clock's 10 ms after 57 ms) may be the shortest,
            # and a few periods of it fit the rest by chance (a bogus 3.3 ms), so the bases are spread over all
            # the gaps, most of which fit, and the longest period that fits wins.
            bases = np.unique(np.quantile(gaps, np.linspace(0, 1, 16)))
            period = self._longest_period(gaps, (bases[:, None] / divisors).ravel(), slack, share=0.8)
        if period is not None:
            return period
        return float(1e9 / np.median(gaps[gaps <= 1.5 * quartile]))  # one period apart: the shorter gaps

    @staticmethod
    def _longest_period(gaps: np.ndarray, periods: np.ndarray, slack: float, share: float,
                        chance: float = 1e-3) -> float | None:
        """The rate (Hz) of the longest of ``periods`` (ns, 1 ms or more) of which ``share`` of the gaps are
        whole multiples within ``slack``, refined by all the gaps that fit it; None if none is.

        A clock late every few frames by the same amount (gaps of 29.6, 33.3 and 37.0 ms, over and over) also
        fits a short period (3.7 ms: 8, 9 and 10 of them) with most frames lost; but frames lost at random
        would leave some gaps of fewer periods. A period is kept only where the shortest gap's multiple m is
        not less likely than ``chance`` under random loss at the rate it implies (q: no gap under m periods,
        q**(m-1) for each of the n gaps)."""
        periods = np.sort(periods[periods >= 1e6])[::-1]
        multiples = gaps[None, :] / periods[:, None]
        whole = np.round(multiples)
        near = (np.abs(multiples - whole) <= slack) & (whole >= 1)
        count = near.sum(axis=1)
        fits = count >= share * gaps.size - 1e-9
        whole_near = np.where(near, whole, 0.0)
        lost = 1.0 - count / np.maximum(whole_near.sum(axis=1), 1.0)
        shortest = np.where(near, whole, np.inf).min(axis=1, initial=np.inf)
        shortest[count == 0] = 1.0  # fits nothing: no likelihood to weigh
        log_likelihood = count * (shortest - 1) * np.log(np.maximum(lost, 1e-12))
        fits &= (shortest <= 1) | (log_likelihood >= np.log(chance))
        if not fits.any():
            return None
        best = int(np.flatnonzero(fits)[0])
        return float(1e9 * whole_near[best].sum() / gaps[near[best]].sum())

    def describe(self, now_ns: int) -> str:
        received, stamped = self.received_hz(now_ns), self.stamped_hz(now_ns)
        text = f"{received:.1f} images/s received"
        if stamped is not None:
            text += f" of the camera's {stamped:.1f} Hz (by their stamps)"
            if received < 0.8 * stamped:
                text += "; frames are lost on the way (docs/ros.md, \"Large images\")"
        return text


@dataclass
class Context:
    frames: np.ndarray        # (K, S, S, 3) uint8, preprocessed
    states: np.ndarray        # (K, D) float32
    actions: np.ndarray       # (K-1, A) float32, the actions between the context frames
    stamp_ns: int             # the last grid time (the newest context frame lies within the tolerance of it)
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
        self.camera_rate = RateMeter()
        self.streams = RobotStreams(mapping, history_ns=round(history_s * 1e9))
        self.stream_rates = {topic: RateMeter() for topic in self.streams.topics()}

    def add_image(self, stamp_ns: int, rgb: np.ndarray, received_ns: int | None = None) -> None:
        """``received_ns``: when it arrived (default: its stamp), for the received rate."""
        self.images.append((stamp_ns, crop_and_resize(rgb, self.image_size)))
        self.camera_size = (int(rgb.shape[1]), int(rgb.shape[0]))
        self.camera_rate.add(stamp_ns if received_ns is None else received_ns, stamp_ns)

    def add_stream(self, topic: str, msg, received_ns: int) -> None:
        """A state or action message (``robot.streams``); counted at ``received_ns`` for its rate."""
        self.stream_rates[topic].add(received_ns, received_ns)
        self.streams.add(topic, msg)

    def grid_ends(self, stamps: np.ndarray, anchor: int) -> list[int]:
        """Where a grid ending near the image at ``anchor`` may end: at it, else shifted (by at most the
        tolerance) to the midpoints that put an arrived image and the anchor equally far from their grid
        times, the smallest shifts first (in whole ms; earlier before later)."""
        tolerance, shifted = self.window.tolerance_ns, []
        for j in range(1, self.context_frames):
            target = anchor - j * self.period_ns
            near = stamps[np.abs(stamps - target) <= 2 * tolerance]
            shifted += [int(anchor + (b - target) // 2) for b in near if b != target]
        return [int(anchor)] + sorted(set(shifted), key=lambda end: (abs(end - anchor) // 10**6, end > anchor))

    def context(self, now_ns: int, max_age_ns: int) -> Context:
        """The newest complete context; InputError says what is missing or stale, and the camera's rates."""
        try:
            return self._context(now_ns, max_age_ns)
        except InputError as error:
            raise InputError(f"{error}; {self.camera_rate.describe(now_ns)}") from None

    def _context(self, now_ns: int, max_age_ns: int) -> Context:
        state = self.streams.mapping.state
        if not self.images or self.streams.count(state) == 0:
            dropped = "; ".join(f"{topic}: {count} {reason}" for topic, reasons in self.streams.dropped.items()
                                for reason, count in reasons.items())
            raise InputError(f"no context yet: received {len(self.images)} image(s) and "
                             f"{self.streams.count(state)} state message(s) ({state.describe()})"
                             + (f", left out {dropped}" if dropped else "")
                             + "; is the camera publishing and the robot mapping right?")
        ordered = sorted(self.images, key=lambda item: item[0])
        stamps = np.array([s for s, _ in ordered], dtype=np.int64)
        fresh = stamps[stamps >= now_ns - max_age_ns][::-1][:ANCHORS_TRIED]
        if fresh.size == 0:
            raise InputError(f"context is stale: the newest image is {(now_ns - stamps[-1]) / 1e9:.2f} s old "
                             f"(limit {max_age_ns / 1e9:.2f} s)")
        context_frames, tolerance = self.context_frames, self.window.tolerance_ns
        problem = ""
        for anchor in fresh:
            ends = iter(self.grid_ends(stamps, int(anchor)))
            for end in ends:  # the grid at the anchor, else the nearest shifted one whose images all arrived
                grid = end - self.period_ns * np.arange(context_frames - 1, -1, -1, dtype=np.int64)
                index, error = nearest(stamps, grid)
                if not np.any(error > tolerance):
                    break
                if end == anchor:
                    missing = ", ".join(f"{(g - anchor) / 1e6:+.0f} ms" for g in grid[error > tolerance])
                    problem = f"no image within {tolerance / 1e6:.0f} ms of context time(s) {missing}"
            else:
                continue
            states, state_ok = self.streams.states(grid, self.window)
            actions, action_ok = self.streams.actions(grid[:-1], self.window, self.period_ns)
            if not state_ok.all():
                problem = (f"no state ({state.describe()}) at context time(s) {offsets(grid, end, ~state_ok)}: a "
                           f"gap longer than {self.window.bridge_ns / 1e6:.0f} ms, or no message yet")
            elif not action_ok.all():
                problem = (f"no action ({self.streams.mapping.action.describe()}) at context time(s) "
                           f"{offsets(grid, end, np.append(~action_ok, False))}")
            else:
                return Context(np.stack([ordered[i][1] for i in index]), states, actions, int(end),
                               float(error.max()) / 1e6, self.camera_size)
        raise InputError(f"{problem} (relative to the newest usable image; tried the {fresh.size} newest)")


def offsets(grid: np.ndarray, end: int, where: np.ndarray) -> str:
    """The grid times ``where`` is true, in ms from the grid's end."""
    return ", ".join(f"{(g - end) / 1e6:+.0f} ms" for g in grid[where])


def explicit_context(images: list[np.ndarray], stamps_ns: list[int], states: np.ndarray, actions: np.ndarray | None,
                     image_size: int, period_ns: int, tolerance_ns: int, now_ns: int, max_age_ns: int) -> Context:
    """A context a request brings itself: K camera images (oldest first) with their stamps, K states and
    K-1 actions (None: the next measured state). Refused, naming the problem, unless the images share
    one size at least the model's, the stamps step at the training rate, and the newest is fresh."""
    context_frames = len(images)
    states = np.asarray(states, dtype=np.float32)
    if len(stamps_ns) != context_frames or len(states) != context_frames:
        raise InputError(f"an explicit context needs as many stamps and states as images, got {context_frames} images, "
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
    actions = next_state_actions(states) if actions is None else \
        np.asarray(actions, np.float32).reshape(context_frames - 1, -1)
    height, width = next(iter(sizes))
    return Context(frames, states, actions, int(stamps[-1]), 0.0, (int(width), int(height)))
