"""Recorded pushes read from rosbag2 with ``rosbags``: streams, segmentation, synchronised episodes.

Any rosbag2 that ``rosbags`` reads works: mcap or sqlite3 storage, compressed
or not, split into several files, or a bare ``.mcap``/``.db3`` file recorded by
another tool. Images may be ``sensor_msgs/msg/Image`` in the encodings of
``vidpred_ros.messages`` or ``sensor_msgs/msg/CompressedImage`` (jpeg, png);
state and action are ``geometry_msgs/msg/PoseStamped``. Stamps are the
messages' header stamps.

Two passes over the images keep memory small on long bags: the first reads
only their stamps (straight from the CDR header), the second decodes and
downsamples the images that the synchronised grid selected.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from vidpred_ros.data.format import Episode, EpisodeInfo, SourceReport
from vidpred_ros.data.preprocess import crop_and_resize
from vidpred_ros.data.sync import synchronise
from vidpred_ros.data.vectors import pose_message_to_vector
from vidpred_ros.errors import InputError
from vidpred_ros.messages import message_to_rgb, stamp_to_ns
from vidpred_ros.options import check, option, settings
from vidpred_ros.topics import Topics

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
SEGMENTATIONS = ("events", "gaps", "window")


@dataclass(frozen=True)
class ConversionOptions:
    """How recorded streams become episodes (``vidpred bag2shards`` flags, recorded in each shard)."""

    topics: Topics = Topics()
    image_size: int = option(64, "side of the square model image in pixels", low=1)
    rate_hz: float = option(10.0, "training rate in Hz", above=0.0, flag="rate")
    tolerance_s: float = option(0.03, "max sync error in seconds", above=0.0, flag="tolerance")
    segment: str = option("events", "how pushes are found: push events, pauses of the commanded pose, "
                          "or fixed windows", choices=SEGMENTATIONS)
    gap_s: float = option(0.25, "--segment gaps: seconds between pushes", above=0.0, flag="gap")
    window: int = option(30, "--segment window: frames per episode", low=1)
    min_frames: int = option(10, "drop shorter episodes (the training length)", low=1)

    def __post_init__(self) -> None:
        check(self)

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)

    def snapshot(self) -> dict[str, Any]:
        """The settings as a shard records them (topics are recorded per episode)."""
        return {f.name: getattr(self, f.name) for f, _ in settings(type(self))}


def header_stamp_ns(raw: bytes | memoryview) -> int:
    """The header stamp of a serialised message whose first field is a std_msgs/Header."""
    little = bytes(raw[1:2]) == b"\x01"  # CDR encapsulation: 0x0001 little endian, 0x0000 big
    sec, nanosec = struct.unpack("<iI" if little else ">iI", bytes(raw[4:12]))
    return sec * 1_000_000_000 + nanosec


def _connection(reader: AnyReader, bag: Path, topic: str, types: tuple[str, ...], role: str):
    matching = [c for c in reader.connections if c.topic == topic]
    if not matching:
        raise InputError(f"bag {bag}: {role} topic {topic!r} is missing; the bag has "
                         f"{sorted({c.topic for c in reader.connections})}")
    msgtype = matching[0].msgtype
    if msgtype not in types:
        raise InputError(f"bag {bag}: {role} topic {topic!r} has type {msgtype}, expected {' or '.join(types)}")
    return matching


def _segments(bag: Path, options: ConversionOptions, events: list[tuple[int, str]], action_stamps: np.ndarray,
              image_stamps: np.ndarray) -> list[tuple[int, int, dict[str, Any]]]:
    """(start_ns, end_ns, info) of each push, by the chosen segmentation."""
    if options.segment == "events":
        segments, start, meta = [], None, {}
        for stamp, text in events:
            try:
                event = json.loads(text)
            except json.JSONDecodeError:
                event = {"event": text.strip()}
            kind = event.get("event") if isinstance(event, dict) else None
            if kind == "start":
                start, meta = stamp, {k: v for k, v in event.items() if k != "event"}
            elif kind == "end" and start is not None:
                segments.append((start, stamp, meta))
                start = None
        if not segments and not events:
            raise InputError(f"bag {bag}: no push events on {options.topics.events!r}; "
                             f"use --segment gaps or window")
        return segments
    if options.segment == "gaps":
        if action_stamps.size == 0:
            return []
        breaks = np.flatnonzero(np.diff(action_stamps) > options.gap_s * 1e9)
        starts = np.concatenate([[0], breaks + 1])
        stops = np.concatenate([breaks, [action_stamps.size - 1]])
        return [(int(action_stamps[a]), int(action_stamps[b]), {}) for a, b in zip(starts, stops)]
    if options.segment == "window":
        return [(int(image_stamps[0]), int(image_stamps[-1]), {})] if image_stamps.size else []
    raise InputError(f"segment must be one of {list(SEGMENTATIONS)}, got {options.segment!r}")


def read_episodes(bag: str | Path,
                  options: ConversionOptions = ConversionOptions()) -> tuple[list[Episode], SourceReport]:
    """Synchronised episodes of a bag, and a report (counts, dropped grid points)."""
    bag = Path(bag)
    if not bag.exists():
        raise InputError(f"bag {bag} does not exist")
    try:
        return _read_episodes(bag, options)
    except InputError:
        raise
    except Exception as error:  # rosbags, mcap and sqlite3 raise many types on corrupt files
        raise InputError(f"bag {bag} cannot be read: {type(error).__name__}: {error}") from error


def _read_episodes(bag: Path, options: ConversionOptions) -> tuple[list[Episode], SourceReport]:
    topics = options.topics
    with AnyReader([bag]) as reader:
        if reader.message_count == 0:
            raise InputError(f"bag {bag} is empty")
        image_connections = _connection(reader, bag, topics.image, IMAGE_TYPES, "camera")
        state_connections = _connection(reader, bag, topics.pose, (POSE_TYPE,), "state")
        action_connections = _connection(reader, bag, topics.command, (POSE_TYPE,), "action")
        event_connections = [c for c in reader.connections if c.topic == topics.events]

        image_stamps = np.array([header_stamp_ns(raw) for _, _, raw in
                                 reader.messages(connections=image_connections)], dtype=np.int64)
        streams: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for role, connections in (("state", state_connections), ("action", action_connections)):
            stamps, vectors = [], []
            for connection, _, raw in reader.messages(connections=connections):
                msg = reader.deserialize(raw, connection.msgtype)
                stamps.append(stamp_to_ns(msg.header.stamp))
                vectors.append(pose_message_to_vector(msg))
            order = np.argsort(np.array(stamps, dtype=np.int64), kind="stable")
            streams[role] = (np.array(stamps, dtype=np.int64)[order],
                             np.array(vectors, dtype=np.float32).reshape(-1, 5)[order])
        events = [(stamp, reader.deserialize(raw, c.msgtype).data)
                  for c, stamp, raw in reader.messages(connections=event_connections)]
        if image_stamps.size == 0:
            raise InputError(f"bag {bag}: camera topic {topics.image!r} has no messages")

        image_order = np.argsort(image_stamps, kind="stable")
        sorted_images = image_stamps[image_order]
        stamps = {"image": sorted_images, "state": streams["state"][0], "action": streams["action"][0]}
        plans = []  # (run, info) per episode
        dropped = 0
        for start, end, meta in _segments(bag, options, events, stamps["action"], sorted_images):
            runs, lost = synchronise(stamps, start, end, options.period_ns, round(options.tolerance_s * 1e9),
                                     anchor="image", min_length=options.min_frames)
            dropped += lost
            for run in runs:
                pieces = ([run] if options.segment != "window" else
                          [run.slice(a, a + options.window) for a in
                           range(0, len(run.grid_ns) - options.window + 1, options.window)])
                plans.extend((piece, meta) for piece in pieces)

        # Second pass: decode only the images the grid picked (by their position in bag order).
        wanted: dict[int, list[tuple[int, int]]] = {}
        for episode_index, (run, _) in enumerate(plans):
            for frame, sorted_index in enumerate(run.indices["image"]):
                wanted.setdefault(int(image_order[sorted_index]), []).append((episode_index, frame))
        size = options.image_size
        images = [np.zeros((len(run.grid_ns), size, size, 3), dtype=np.uint8) for run, _ in plans]
        for position, (connection, _, raw) in enumerate(reader.messages(connections=image_connections)):
            if position in wanted:
                try:
                    rgb = message_to_rgb(reader.deserialize(raw, connection.msgtype), connection.msgtype)
                except InputError as error:
                    raise InputError(f"bag {bag}: camera topic {topics.image!r}: {error}") from error
                small = crop_and_resize(rgb, size)
                for episode_index, frame in wanted[position]:
                    images[episode_index][frame] = small

    episodes = []
    for (run, meta), frames in zip(plans, images):
        info = EpisodeInfo(source_bag=str(bag), segment=options.segment,
                           topics={"image": topics.image, "state": topics.pose, "action": topics.command},
                           time_range_ns=(int(run.grid_ns[0]), int(run.grid_ns[-1])),
                           sync_error_ms=run.error_summary_ms(), push=meta or None)
        episodes.append(Episode(frames, streams["state"][1][run.indices["state"]],
                                streams["action"][1][run.indices["action"]], info))
    report = SourceReport(str(bag), len(episodes), int(sum(len(e.images) for e in episodes)),
                          int(image_stamps.size), dropped)
    return episodes, report
