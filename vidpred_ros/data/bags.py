"""Recorded pushes read from rosbag2 with ``rosbags``: streams, segmentation, synchronised episodes.

Any rosbag2 that ``rosbags`` reads works: mcap or sqlite3 storage, compressed
or not, split into several files, or a bare ``.mcap``/``.db3`` file recorded by
another tool. Which topics are the camera, the state and the action is the
robot mapping's (``robot.mapping``); images may be ``sensor_msgs/msg/Image`` in the
encodings of ``vidpred_ros.robot.messages`` or ``sensor_msgs/msg/CompressedImage``.
Everything is timed by the messages' header stamps, never by the bag's receive
times (which a re-recording replaces); push events carry their own stamp, and
events without one are mapped from receive time to header time through the
camera's offset between the two.

One pass reads the bag: every chunk of a bag holds every topic, so each
extra pass would read all images again (~0.3 ms per 640x480 image). Raw
images are downsampled as they come (a view of the message, 0.2-0.5 ms; the
pass keeps the model-size frames, 12 KB each at 64 px, and no full image);
compressed images are decoded afterwards, only those the synchronised grid
selected, in a second pass over the camera topic.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from PIL import Image as PILImage
from rosbags.highlevel import AnyReader

from vidpred_ros.data.cdr import compressed_image_fields, image_fields, pose_stamped
from vidpred_ros.data.format import Episode, EpisodeInfo, SourceReport
from vidpred_ros.errors import InputError
from vidpred_ros.options import check, option, settings
from vidpred_ros.robot.mapping import EVENT_TYPE, POSE_TYPE, TF_TOPICS, RobotMapping
from vidpred_ros.robot.messages import ENCODINGS, image_to_rgb, message_to_rgb
from vidpred_ros.robot.preprocess import crop_and_resize
from vidpred_ros.robot.streams import RobotStreams, isolated_jumps
from vidpred_ros.robot.sync import (
    bridge_option,
    complete_runs,
    error_summary_ms,
    grid,
    nearest,
    tolerance_option,
)
from vidpred_ros.robot.tracks import Window
from vidpred_ros.typed_json import dump

SEGMENTATIONS = ("auto", "events", "gaps", "window")
INSPECT_HINT = "run `vidpred inspect BAG` for its topics and a suggested robot mapping"


@dataclass(frozen=True)
class ConversionOptions:
    """How recorded streams become episodes (``vidpred bag2shards`` flags, recorded in each shard)."""

    robot: str = option("sim", "robot mapping: a shipped name (sim, tf_arm, joint_arm) or a YAML file")
    image_size: int = option(64, "side of the square model image in pixels", low=1)
    rate_hz: float = option(10.0, "training rate in Hz", above=0.0, flag="rate")
    tolerance_s: float = tolerance_option()
    bridge_s: float = bridge_option()
    segment: str = option("auto", "how pushes are found: the mapping's push events, pauses of the action stream, "
                          "or fixed windows; auto: events where the bag has them, else the pauses of a commanded "
                          "action stream, else windows", choices=SEGMENTATIONS)
    gap_s: float = option(0.25, "--segment gaps: seconds between pushes", above=0.0, flag="gap")
    window: int = option(30, "--segment window: frames per episode", low=1)
    min_frames: int = option(10, "drop shorter episodes (the training length)", low=1)

    def __post_init__(self) -> None:
        check(self)

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)

    @property
    def sync_window(self) -> Window:
        return Window(round(self.tolerance_s * 1e9), round(self.bridge_s * 1e9))

    def mapping(self) -> RobotMapping:
        return RobotMapping.load(self.robot)

    def snapshot(self) -> dict[str, Any]:
        """The settings as a shard records them, with the robot mapping itself."""
        settings_ = {f.name: getattr(self, f.name) for f, _ in settings(type(self))}
        return {**settings_, "robot": dump(self.mapping())}


def _connections(reader: AnyReader, bag: Path, topic: str, types: tuple[str, ...], role: str) -> list:
    matching = [c for c in reader.connections if c.topic == topic]
    if not matching:
        raise InputError(f"bag {bag}: {role} topic {topic!r} is missing; the bag has "
                         f"{sorted({c.topic for c in reader.connections})}; {INSPECT_HINT}")
    msgtype = matching[0].msgtype
    if msgtype not in types:
        raise InputError(f"bag {bag}: {role} topic {topic!r} has type {msgtype}, expected {' or '.join(types)}; "
                         f"{INSPECT_HINT}")
    return matching


def _messages(reader: AnyReader, connections: list):
    """The messages of these connections; none for none (rosbags reads every connection when given an empty list)."""
    return reader.messages(connections=connections) if connections else iter(())


def _non_finite_field(value: Any, path: str = "") -> tuple[str, float] | None:
    """The first NaN or infinity in parsed JSON and where it is (``physics[4].com_offset_m[0]``), or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else (path, value)
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        found = _non_finite_field(item, f"{path}[{key}]" if isinstance(key, int) else f"{path}.{key}".lstrip("."))
        if found is not None:
            return found
    return None


def _event_stamps(events: list[tuple[int, str]], image_receive: np.ndarray, image_header: np.ndarray,
                  tolerance_ns: int, where: str) -> list[tuple[int, dict[str, Any]]]:
    """Each event as (header-time stamp, fields): its own ``stamp_ns``; else its receive time moved by
    the camera's receive-minus-header offset at that moment (a re-recorded bag shifts receive times),
    and where it had to be moved, onto the nearest camera stamp within the tolerance, since delivery
    jitter blurs the offset by milliseconds and a push's markers are sent with its frames.

    An event with a NaN or an infinity is refused (``where`` names the bag and topic): Python's
    ``json`` reads them, but a shard's JSON may not hold them, and they mark a broken recording.
    """
    out = []
    order = np.argsort(image_receive, kind="stable")
    receive, offset = image_receive[order], (image_receive - image_header)[order]
    headers = np.sort(image_header)
    for received, text in events:
        try:
            event = json.loads(text)
        except json.JSONDecodeError:
            event = {"event": text.strip()}
        if not isinstance(event, dict):
            event = {"event": str(event)}
        bad = _non_finite_field(event)
        if bad is not None:
            raise InputError(f"{where}: the event received at {received} ns has {bad[0]} = {bad[1]}; "
                             f"its fields must be finite numbers")
        stamp = event.pop("stamp_ns", None)
        if not isinstance(stamp, int) and receive.size:
            index, _ = nearest(receive, np.array([received], dtype=np.int64))
            stamp = int(received - offset[index[0]])
            closest, distance = nearest(headers, np.array([stamp], dtype=np.int64))
            if offset[index[0]] != 0 and distance[0] <= tolerance_ns:  # moved: undo the jitter
                stamp = int(headers[closest[0]])
        elif not isinstance(stamp, int):
            stamp = received
        out.append((stamp, event))
    return sorted(out, key=lambda item: item[0])


@dataclass(frozen=True)
class _Segment:
    """One push: its start and end (header time, ns), the fields its start event carried, and whether
    its bounds are markers (stamped by any node's clock) rather than stamps of the streams."""

    start_ns: int
    end_ns: int
    push: dict[str, Any]
    marked: bool = False


def _segments(bag: Path, options: ConversionOptions, mapping: RobotMapping, events: list[tuple[int, dict]] | None,
              gap_stamps: np.ndarray, image_stamps: np.ndarray) -> tuple[str, list[_Segment]]:
    """The segmentation used and each push."""
    segment = options.segment
    if segment == "auto":  # markers; else the pauses of a commanded stream; else fixed windows
        segment = "events" if events is not None else "gaps" if mapping.action.source != "next_state" else "window"
    if segment == "events":
        if events is None:
            raise InputError(f"bag {bag}: no push events (the mapping's events topic {mapping.events!r} has no "
                             f"messages in the bag); use --segment gaps or window")
        segments, start, meta = [], None, {}
        for stamp, event in events:
            kind = event.get("event")
            if kind == "start":
                start, meta = stamp, {k: v for k, v in event.items() if k != "event"}
            elif kind == "end" and start is not None:
                segments.append(_Segment(start, stamp, meta, marked=True))
                start = None
        return segment, segments
    if segment == "gaps":
        if gap_stamps.size == 0:
            return segment, []
        breaks = np.flatnonzero(np.diff(gap_stamps) > options.gap_s * 1e9)
        starts = np.concatenate([[0], breaks + 1])
        stops = np.concatenate([breaks, [gap_stamps.size - 1]])
        return segment, [_Segment(int(gap_stamps[a]), int(gap_stamps[b]), {})
                         for a, b in zip(starts, stops, strict=True)]
    return segment, [_Segment(int(image_stamps[0]), int(image_stamps[-1]), {})] if image_stamps.size else []


class _CameraFrames:
    """The camera's messages in bag order: stamps, and model-size frames of raw images made as they are read.

    A raw image that cannot be read is kept as its error, raised only if the grid selects it; an image without
    pixels, or whose size disagrees with its fields, is left out and counted, and so (``drop_other_formats``)
    is an image of another size or encoding than most of the camera's. Compressed images are sized from their
    own headers and decoded later, only those the grid selects, found again by their place in the topic.
    """

    def __init__(self, bag: Path, topic: str, msgtype: str, size: int, streams: RobotStreams):
        self.bag, self.topic, self.size, self.streams = bag, topic, size, streams
        self.compressed = msgtype == "sensor_msgs/msg/CompressedImage"
        self.headers: list[int] = []
        self.received: list[int] = []
        self.frames: list[np.ndarray | InputError] = []  # raw images: one per kept message
        self.formats: list[tuple[int, int, str]] = []     # raw images: width, height, encoding
        self.positions: list[int] = []  # each kept message's place in the camera topic
        self.count = 0

    def add(self, timestamp: int, raw: bytes) -> None:
        position, self.count = self.count, self.count + 1
        if self.compressed:
            stamp, _, data = compressed_image_fields(raw)
            try:  # the size from the image's own header (PNG's IHDR, JPEG's SOF): nothing is decoded here
                with PILImage.open(io.BytesIO(data)) as header:
                    width, height, kind = *header.size, f"{header.format} {header.mode}"
            except (OSError, SyntaxError, ValueError):
                self.streams.drop(self.topic, "not a readable compressed image")
                return
            self._keep(position, stamp, timestamp)
            self.formats.append((width, height, kind))
            return
        image = image_fields(raw)
        if image.width == 0 or image.height == 0:
            self.streams.drop(self.topic, "no pixels")
            return
        channels, depth, _ = ENCODINGS.get(image.encoding, (0, 0, False))
        if len(image.data) != image.step * image.height or image.step < image.width * channels * depth:
            self.streams.drop(self.topic, "a size that disagrees with its fields")
            return
        self._keep(position, image.stamp_ns, timestamp)
        self.formats.append((image.width, image.height, image.encoding))
        try:
            self.frames.append(crop_and_resize(image_to_rgb(image), self.size))
        except InputError as error:
            self.frames.append(error)

    def _keep(self, position: int, stamp: int, received: int) -> None:
        self.positions.append(position)
        self.headers.append(stamp)
        self.received.append(received)

    def _leave_out(self, bad: np.ndarray, reason: str) -> None:
        keep = np.flatnonzero(~bad)
        for name in ("headers", "received", "positions", "formats", *(() if self.compressed else ("frames",))):
            setattr(self, name, [getattr(self, name)[i] for i in keep])
        self.streams.drop(self.topic, reason, int(bad.sum()))

    def drop_isolated_jumps(self) -> None:
        """Leave out the images whose header stamp jumps far from both neighbours' and back (``streams``)."""
        bad = isolated_jumps(np.array(self.headers, np.float64)[:, None])
        if bad.any():
            self._leave_out(bad, "an isolated jump (a corrupt value or stamp?)")

    def drop_other_formats(self) -> None:
        """Leave out the images of another size or encoding than most of the camera's: a model's frames
        are crops of one camera image, and mixing two would mix two views."""
        if not self.formats:
            return
        names = [f"{w}x{h} {e}" for w, h, e in self.formats]
        main = max(dict.fromkeys(names), key=names.count)  # the most common; of equals, the first seen
        bad = np.array([name != main for name in names])
        if bad.any():
            self._leave_out(bad, f"another size or encoding than the camera's {main}")

    def period_ns(self) -> int | None:
        """The camera's period: the median step between its (sorted) stamps."""
        stamps = np.sort(np.array(self.headers, dtype=np.int64))
        return int(np.median(np.diff(stamps))) if stamps.size > 2 else None

    def select(self, reader: AnyReader, connections: list, picks: list[np.ndarray]) -> list[np.ndarray]:
        """(len(p), size, size, 3) frames for each array p of indices into the kept messages."""
        if self.compressed:
            decoded = self._decode(reader, connections, {self.positions[int(i)] for p in picks for i in p})
            chosen = {int(i): decoded[self.positions[int(i)]] for p in picks for i in p}
        else:
            chosen = {int(i): self.frames[i] for p in picks for i in p}
        for index, frame in chosen.items():
            if isinstance(frame, InputError):
                raise InputError(f"bag {self.bag}: camera topic {self.topic!r}, message {self.positions[index]}: "
                                 f"{frame}") from frame
        return [np.stack([chosen[int(i)] for i in p]) for p in picks]

    def _decode(self, reader: AnyReader, connections: list, wanted: set[int]) -> dict[int, np.ndarray | InputError]:
        decoded: dict[int, np.ndarray | InputError] = {}
        for position, (connection, _, raw) in enumerate(_messages(reader, connections)):
            if position in wanted:
                try:
                    decoded[position] = crop_and_resize(message_to_rgb(reader.deserialize(raw, connection.msgtype),
                                                                       connection.msgtype), self.size)
                except InputError as error:
                    decoded[position] = error
        return decoded


def _located(bag: Path, messages: Iterator) -> Iterator:
    """The messages, numbered per topic; a read error names the bag, the topic and the position it reached."""
    counts: dict[str, int] = {}
    last = None
    iterator = iter(messages)
    while True:
        try:
            connection, timestamp, raw = next(iterator)
        except StopIteration:
            return
        except Exception as error:  # rosbags, mcap and sqlite3 raise many types on corrupt or truncated files
            where = (f"after message {counts[last[0]] - 1} of topic {last[0]!r} (received at {last[1]} ns)"
                     if last else "before its first message")
            raise InputError(f"bag {bag} cannot be read {where}: {type(error).__name__}: {error}") from error
        index = counts.get(connection.topic, 0)
        counts[connection.topic] = index + 1
        last = (connection.topic, timestamp)
        yield connection, timestamp, raw, index


def read_episodes(bag: str | Path,
                  options: ConversionOptions = ConversionOptions()) -> tuple[list[Episode], SourceReport]:
    """Synchronised episodes of a bag, and a report (counts, dropped grid points, the segmentation used)."""
    bag = Path(bag)
    if not bag.exists():
        raise InputError(f"bag {bag} does not exist")
    mapping = options.mapping()
    try:
        return _read_episodes(bag, options, mapping)
    except InputError:
        raise
    except Exception as error:  # rosbags, mcap and sqlite3 raise many types on corrupt files
        raise InputError(f"bag {bag} cannot be read: {type(error).__name__}: {error}") from error


def image_tolerance_ns(options: ConversionOptions, camera_period_ns: int | None) -> int:
    """How far an image may be from its grid time: the tolerance, or, where that is under the camera's own
    period (a 30 Hz camera's frames are 33 ms apart), just over one period, so that a frame lost on the way
    is replaced by its neighbour; never half a grid step, so no image serves two grid times."""
    tolerance = options.sync_window.tolerance_ns
    if camera_period_ns is None:
        return tolerance
    return max(tolerance, min(round(1.1 * camera_period_ns), options.period_ns // 2 - 1_000_000))


@dataclass(frozen=True)
class _Piece:
    """One episode's grid before its images are decoded: grid times, the indices of its images among
    the stamp-sorted camera frames, states, actions, sync errors by role, and its push's fields."""

    times: np.ndarray
    image_index: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    errors: dict[str, np.ndarray]
    push: dict[str, Any]


@dataclass
class _Recorded:
    """What one pass over a bag gathered: the camera frames, the state/action streams, push events."""

    frames: _CameraFrames
    streams: RobotStreams
    events: list[tuple[int, Any]]


def _read_episodes(bag: Path, options: ConversionOptions, mapping: RobotMapping) -> tuple[list[Episode],
                                                                                         SourceReport]:
    with AnyReader([bag]) as reader:
        if reader.message_count == 0:
            raise InputError(f"bag {bag} is empty")
        camera = _connections(reader, bag, mapping.camera.topic, (mapping.camera.type,), "camera")
        recorded = _read_messages(reader, bag, options, mapping, camera)
        frames, streams = recorded.frames, recorded.streams
        image_stamps, image_receive = np.array(frames.headers, np.int64), np.array(frames.received, np.int64)
        if image_stamps.size == 0:
            raise InputError(f"bag {bag}: camera topic {mapping.camera.topic!r} has no usable messages")
        for role, spec in (("state", mapping.state), ("action", mapping.action)):
            if spec.source != "next_state" and streams.count(spec) == 0:
                raise InputError(f"bag {bag}: the {role} stream {spec.describe()} has no messages; {INSPECT_HINT}")
        events = _event_stamps(recorded.events, image_receive, image_stamps, options.sync_window.tolerance_ns,
                               f"bag {bag}, events topic {mapping.events!r}") if recorded.events else None
        image_order = np.argsort(image_stamps, kind="stable")
        sorted_images = image_stamps[image_order]
        gap_spec = mapping.action if mapping.action.source != "next_state" else mapping.state
        segment, segments = _segments(bag, options, mapping, events, streams.stamps(gap_spec), sorted_images)
        lost = LostCounter(options.period_ns)
        pieces, covered = _pieces(segments, segment == "window", sorted_images, streams, options, mapping,
                                  image_tolerance_ns(options, frames.period_ns()), lost)
        images = frames.select(reader, camera, [image_order[piece.image_index] for piece in pieces])

    topics = {"image": mapping.camera.topic, "state": mapping.state.describe(), "action": mapping.action.describe()}
    episodes = [Episode(clip, piece.states.astype(np.float32), piece.actions.astype(np.float32),
                        EpisodeInfo(source_bag=str(bag), segment=segment, topics=topics,
                                    time_range_ns=(int(piece.times[0]), int(piece.times[-1])),
                                    sync_error_ms=error_summary_ms(piece.errors), push=piece.push or None))
                for piece, clip in zip(pieces, images, strict=True)]
    period = options.period_ns
    kept = int(sum(len(e.images) for e in episodes))
    recorded_s = (int(sorted_images[-1]) - int(sorted_images[0])) / 1e9 + period / 1e9
    lost.seconds["outside the pushes"] = max(0.0, recorded_s - covered * period / 1e9)
    report = SourceReport(str(bag), len(episodes), kept, int(image_stamps.size), sum(lost.frames.values()),
                          segment=segment, dropped_messages=dict(streams.dropped), lost_frames=dict(lost.frames),
                          lost_seconds={reason: round(v, 3) for reason, v in lost.seconds.items()},
                          recorded_seconds=round(recorded_s, 3), kept_seconds=round(kept * period / 1e9, 3),
                          checksums=not _stored_in_sqlite3(bag))
    return episodes, report


def _stored_in_sqlite3(bag: Path) -> bool:
    files = [bag] if bag.is_file() else list(bag.iterdir())
    return any(path.suffix == ".db3" for path in files)


def _read_messages(reader: AnyReader, bag: Path, options: ConversionOptions, mapping: RobotMapping,
                   camera: list) -> _Recorded:
    """The one pass over the bag: camera frames downsampled as they come, state/action streams, events."""
    in_bag = {c.topic for c in reader.connections}
    streams = RobotStreams(mapping, read_tf=any(topic in in_bag for topic in TF_TOPICS))
    stream_connections = []
    for topic, msgtype in streams.topics().items():
        if topic in TF_TOPICS and topic not in in_bag and (mapping.state.source != "tf" or topic == "/tf_static"):
            continue  # a chain may be all dynamic; transforms only where the bag has them
        stream_connections += _connections(reader, bag, topic, (msgtype,), "state/action")
    event_connections = [c for c in reader.connections if c.topic == mapping.events]
    if event_connections and event_connections[0].msgtype != EVENT_TYPE:
        raise InputError(f"bag {bag}: events topic {mapping.events!r} has type {event_connections[0].msgtype}, "
                         f"expected {EVENT_TYPE}")
    recorded = _Recorded(_CameraFrames(bag, mapping.camera.topic, mapping.camera.type, options.image_size, streams),
                         streams, [])
    event_ids = {c.id for c in event_connections}
    for connection, timestamp, raw, index in _located(bag, _messages(reader, camera + stream_connections +
                                                                         event_connections)):
        try:
            if connection.topic == mapping.camera.topic:
                recorded.frames.add(timestamp, raw)
            elif connection.id in event_ids:
                recorded.events.append((timestamp, reader.deserialize(raw, connection.msgtype).data))
            elif connection.msgtype == POSE_TYPE:
                streams.add_pose(connection.topic, *pose_stamped(raw))
            else:
                streams.add(connection.topic, reader.deserialize(raw, connection.msgtype))
        except InputError as error:
            raise InputError(f"bag {bag}: topic {connection.topic!r}, message {index} (received at {timestamp} "
                             f"ns): {error}") from None
        except Exception as error:  # a message rosbags cannot deserialise
            raise InputError(f"bag {bag}: topic {connection.topic!r}, message {index} (received at {timestamp} "
                             f"ns) cannot be read: {type(error).__name__}: {error}") from error
    streams.drop_isolated_jumps()
    recorded.frames.drop_isolated_jumps()
    recorded.frames.drop_other_formats()
    return recorded


def _pieces(segments: list[_Segment], windowed: bool, sorted_images: np.ndarray,
            streams: RobotStreams, options: ConversionOptions, mapping: RobotMapping, image_tolerance: int,
            lost: LostCounter) -> tuple[list[_Piece], int]:
    """Each segment's synchronised grid cut into complete runs of at least ``min_frames`` (or into windows),
    with every grid point that reaches no piece counted in ``lost`` by reason; and how many grid points the
    segments covered."""
    window, period = options.sync_window, options.period_ns
    pieces, covered = [], 0
    for segment in segments:
        times = grid(sorted_images, segment.start_ns, segment.end_ns, period, image_tolerance,
                     start_within_ns=window.tolerance_ns if segment.marked else None)
        if times.size == 0:
            continue
        covered += times.size
        image_index, image_error = nearest(sorted_images, times)
        states, state_ok = streams.states(times, window)
        actions, action_ok = streams.actions(times, window, period)
        errors = {"image": image_error}
        for role, spec in (("state", mapping.state), ("action", mapping.action)):
            if spec.source != "next_state":
                errors[role] = nearest(streams.stamps(spec), times)[1]
        has_image = image_error <= image_tolerance
        lost.add("no image within the tolerance (or one camera period)", ~has_image)
        lost.add("no state (a gap in the state stream)", has_image & ~state_ok)
        lost.add("no action (a gap in the action stream)", has_image & state_ok & ~action_ok)
        complete = has_image & state_ok & action_ok
        runs, _ = complete_runs(complete, options.min_frames)
        lost.count("a piece shorter than min_frames", int(complete.sum()) - sum(len(run) for run in runs))
        for run in runs:
            bounds = [(run.begin, run.stop)] if not windowed else \
                [(a, a + options.window) for a in range(run.begin, run.stop - options.window + 1, options.window)]
            lost.count("past a piece's last full window", len(run) - sum(b - a for a, b in bounds))
            pieces += [_Piece(times[a:b], image_index[a:b], states[a:b], actions[a:b],
                              {role: error[a:b] for role, error in errors.items()}, segment.push) for a, b in bounds]
    return pieces, covered


class LostCounter:
    """Grid points of the pushes that reach no shard, and the seconds they stand for, by reason."""

    def __init__(self, period_ns: int):
        self.period_s = period_ns / 1e9
        self.frames: dict[str, int] = {}
        self.seconds: dict[str, float] = {}

    def add(self, reason: str, mask: np.ndarray) -> None:
        self.count(reason, int(np.count_nonzero(mask)))

    def count(self, reason: str, frames: int) -> None:
        if frames:
            self.frames[reason] = self.frames.get(reason, 0) + frames
            self.seconds[reason] = self.seconds.get(reason, 0.0) + frames * self.period_s
