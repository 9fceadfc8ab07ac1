"""Random pushes collected on a robot, as the paper's were: the motions, their timing, and the bags they go into.

The collector drives the arm through the target-pose interface the planner uses
(a geometry_msgs/PoseStamped the robot's driver tracks). Each push is a motion of
``robot.motions`` (the simulator's generator) inside a workspace box and under a
speed limit that have no defaults, since a real arm needs its own:

1. travel, unrecorded: up to the box's top from wherever the tool is, across to
   the push's hover point;
2. settle: hold there until the measured tool is within ``settle_tolerance``
   (or ``settle_timeout`` passed);
3. the motion, recorded: hover, lower, push along a random direction, lift.

Each push is one rosbag2 (``EpisodeRecorder``): ``OUTPUT/episode_000042/``, with
exactly the topics the robot mapping names and its push events, written in a
staging folder and renamed when complete. A restart continues the numbering;
an interrupted push leaves nothing. Episode ``n``'s motion is drawn from
``(seed, n)``, so the pushes do not depend on pauses or restarts.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vidpred_ros.bagfile import TYPESTORE, StagedBag
from vidpred_ros.errors import InputError
from vidpred_ros.fileio import raise_write_failure
from vidpred_ros.options import check, option
from vidpred_ros.robot.mapping import EVENT_TYPE, TF_TOPICS, RobotMapping
from vidpred_ros.robot.motions import MOTIONS, PushBox, limit_speed, plan_motion

EPISODE = re.compile(r"episode_(\d{6})")
STATIC_TOPICS = ("/tf_static",)  # latched: written again at the start of every episode's bag


@dataclass(frozen=True)
class CollectorOptions:
    # No default box or speed: moving a real arm needs its own (config/collector_sim.yaml has the simulator's).
    workspace_low: tuple[float, ...] = option(help="x, y, z lower corner of the tool's box (m, the pose's frame); "
                                                   "pushes go at this z", length=3)
    workspace_high: tuple[float, ...] = option(help="x, y, z upper corner; the tool hovers and travels at this z",
                                               length=3)
    max_speed: float = option(help="fastest the target moves (m/s)", above=0.0)
    robot: str = option("sim", "robot mapping: its topics are recorded (a shipped name or a YAML file)")
    output_dir: str = option("", "folder of the recorded pushes, one bag each; empty: record nothing, publish "
                                 "the push events for `ros2 bag record`")
    episodes: int = option(0, "pushes to collect, then hold the arm and exit; 0: until stopped", low=0)
    seed: int = option(0, "episode n's motion is drawn from (seed, n)", low=0)
    rate_hz: float = option(10.0, "targets per second", above=0.0)
    pace_changes: float = option(0.3, "fraction of pushes that hold still for 3-8 steps and change speed "
                                      "mid-contact", low=0.0, high=1.0)
    hover_waits: float = option(0.3, "fraction of pushes that wait up to 1 s over their start before descending",
                                low=0.0, high=1.0)
    settle_tolerance: float = option(0.01, "how close the measured tool must come to the hover point (m) before a "
                                           "push is recorded", above=0.0)
    settle_timeout: float = option(5.0, "record anyway after this long at the hover point (s)", above=0.0)
    compress: bool = option(False, "zstd compression of the bags' chunks")

    def __post_init__(self) -> None:
        check(self)
        _ = self.box  # validates the corners

    @property
    def box(self) -> PushBox:
        return PushBox.between(self.workspace_low, self.workspace_high)

    @property
    def max_step(self) -> float:
        return self.max_speed / self.rate_hz

    def clamp(self, position: np.ndarray) -> np.ndarray:
        return np.clip(position, self.workspace_low, self.workspace_high)


@dataclass(frozen=True)
class Step:
    """What the collector does this period: the target to send, and a push event if one happens now."""

    target: np.ndarray
    event: str | None = None     # "start" (the first recorded target), "end" (after the last one)
    episode: int | None = None
    motion: str | None = None


def push_motion(options: CollectorOptions, episode: int) -> tuple[str, np.ndarray]:
    """Episode ``episode``'s motion kind and (F, 3) targets under the speed limit, a function of seed and episode."""
    rng = np.random.default_rng([options.seed, episode])
    kind = MOTIONS[int(rng.integers(len(MOTIONS)))]
    paced = bool(rng.random() < options.pace_changes)
    wait = int(rng.integers(1, int(options.rate_hz) + 1)) if rng.random() < options.hover_waits else 0
    path = plan_motion(kind, rng, options.box, paced, wait, options.rate_hz)
    return kind, np.concatenate([path[:1], limit_speed(path[0], path[1:], options.max_step)])


class PushCollector:
    """The collector's motion, period by period, without ROS: ``step(measured)`` gives the next target.

    Phases: travel (to the next push's hover point), settle, push (recorded), and
    held (paused, or all episodes done), where the target is where the tool was.
    """

    def __init__(self, options: CollectorOptions, first_episode: int):
        self.options, self.episode = options, first_episode
        self.done = 0
        self.phase, self.queue, self.held_at = "held", [], None
        self.settle_steps, self.motion = 0, ""
        self.paused = False

    @property
    def finished(self) -> bool:
        return 0 < self.options.episodes <= self.done

    @property
    def recording(self) -> bool:
        return self.phase == "push"

    def _travel(self, measured: np.ndarray) -> None:
        """Up to the box's top where the tool is, then across to the hover point, under the speed limit."""
        o = self.options
        self.motion, self.push = push_motion(o, self.episode)
        here = o.clamp(measured)
        hover = self.push[0]
        corners = np.array([[here[0], here[1], o.workspace_high[2]], hover])
        self.queue = list(limit_speed(here, corners, o.max_step))
        self.phase, self.settle_steps = "travel", 0

    def pause(self, measured: np.ndarray) -> None:
        """Hold where the tool is; a push under way is abandoned (its episode is collected again)."""
        self.paused = True
        self._hold(measured)

    def resume(self) -> None:
        self.paused = False

    def _hold(self, measured: np.ndarray) -> None:
        self.phase, self.queue, self.held_at = "held", [], np.asarray(measured, np.float64).copy()

    def step(self, measured: np.ndarray) -> Step:
        """The next target, given the measured tool position (3,)."""
        measured = np.asarray(measured, np.float64)
        o = self.options
        if self.phase == "held":
            if self.paused or self.finished:
                return Step(self.held_at if self.held_at is not None else measured)
            self._travel(measured)
        if self.phase == "travel":
            if self.queue:
                return Step(self.queue.pop(0))
            self.phase = "settle"
        if self.phase == "settle":
            hover = self.push[0]
            self.settle_steps += 1
            close = np.linalg.norm(measured - hover) <= o.settle_tolerance
            if not close and self.settle_steps < o.settle_timeout * o.rate_hz:
                return Step(hover)
            self.phase, self.queue = "push", list(self.push)
            return Step(self.queue.pop(0), "start", self.episode, self.motion)
        # push
        if self.queue:
            return Step(self.queue.pop(0))
        target, episode = self.push[-1], self.episode
        self.done += 1
        self.episode += 1
        self._hold(target)
        return Step(target, "end", episode, self.motion)


def recorded_topics(mapping: RobotMapping) -> dict[str, str]:
    """Topic -> message type of everything a push's bag holds: the mapping's camera, state, action and events
    (and /tf, /tf_static for a tf source or a frame to transform into)."""
    topics = {mapping.camera.topic: mapping.camera.type}
    for stream in (mapping.state, mapping.action):
        if stream.topic and stream.message_type:
            if topics.get(stream.topic, stream.message_type) != stream.message_type:
                raise InputError(f"robot mapping {mapping.name!r}: topic {stream.topic} is named with two types")
            topics[stream.topic] = stream.message_type
    if "tf" in (mapping.state.source, mapping.action.source) or mapping.reference_frame is not None:
        topics.update(dict.fromkeys(TF_TOPICS, "tf2_msgs/msg/TFMessage"))
    if mapping.events:
        topics[mapping.events] = EVENT_TYPE
    return topics


def episode_name(index: int) -> str:
    return f"episode_{index:06d}"


class EpisodeRecorder:
    """One bag per push under ``folder``, numbered on from the highest there; serialized messages in.

    Messages are the serialized CDR a ROS subscription hands over (rosbag2 stores the same bytes), timed by
    their receive time; push events are written with their own stamp.
    """

    def __init__(self, folder: Path, topics: dict[str, str], events_topic: str | None, compress: bool = False):
        self.folder, self.topics, self.events_topic, self.compress = Path(folder), topics, events_topic, compress
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise_write_failure(self.folder, error)
        self.latched: dict[str, tuple[bytes, int]] = {}
        self.bag: StagedBag | None = None
        self.connections: dict[str, object] = {}
        self.index: int | None = None

    def next_index(self) -> int:
        """One past the highest finished episode; what a stopped run left staged is removed."""
        indices = []
        for path in self.folder.iterdir():
            found = EPISODE.fullmatch(path.name)
            if found and path.is_dir():
                indices.append(int(found.group(1)))
            elif path.name.startswith(".episode_") and path.name.endswith(".partial"):
                shutil.rmtree(path, ignore_errors=True)
        return max(indices, default=-1) + 1

    def start(self, index: int) -> None:
        out = self.folder / episode_name(index)
        if out.exists():
            raise InputError(f"episode bag {out} already exists; the collector numbers on from the highest")
        self.bag, self.index = StagedBag(out, "mcap", self.compress), index
        self.connections = {topic: self.bag.writer.add_connection(topic, msgtype, typestore=TYPESTORE)
                            for topic, msgtype in self.topics.items()}
        for topic, (data, stamp) in self.latched.items():
            self.bag.writer.write(self.connections[topic], stamp, data)

    def write(self, topic: str, data: bytes, receive_ns: int) -> None:
        if topic in STATIC_TOPICS:
            self.latched[topic] = (bytes(data), receive_ns)
        if self.bag is not None:
            self.bag.writer.write(self.connections[topic], receive_ns, data)

    def event(self, event: str, stamp_ns: int, fields: dict) -> None:
        """A push event in the bag, as the simulator records them (``{"event", "stamp_ns", "push", ...}``)."""
        if self.bag is None or self.events_topic is None:
            return
        text = event_text(event, stamp_ns, fields)
        message = TYPESTORE.types[EVENT_TYPE](data=text)
        self.bag.writer.write(self.connections[self.events_topic], stamp_ns,
                              TYPESTORE.serialize_cdr(message, EVENT_TYPE))

    def finish(self) -> Path:
        bag, self.bag = self.bag, None
        return bag.commit()

    def abandon(self) -> None:
        if self.bag is not None:
            self.bag.discard()
            self.bag = None


def event_text(event: str, stamp_ns: int, fields: dict) -> str:
    return json.dumps({"event": event, "stamp_ns": int(stamp_ns), **fields})

