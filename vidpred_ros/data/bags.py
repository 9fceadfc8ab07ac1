"""Reading recorded pushes back from rosbag2 files with ``rosbags``.

For now this reads bags laid out like ``vidpred simulate`` writes them: rgb8
images, measured and commanded poses stamped together, pushes delimited by the
event topic. Time synchronisation of independent streams, other encodings and
other segmentations belong to the bag converter.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2.errors import ReaderError

from vidpred_ros.data.vectors import pose_to_vector
from vidpred_ros.errors import InputError
from vidpred_ros.sim.record import Topics


@dataclass
class RecordedPush:
    """One motion from a bag: (T, H, W, 3) uint8 images, (T, 5) states and actions, stamps in ns."""

    index: int
    motion: str
    stamps_ns: np.ndarray
    images: np.ndarray
    states: np.ndarray
    actions: np.ndarray


def image_to_array(msg) -> np.ndarray:
    """sensor_msgs/Image rgb8 to (H, W, 3) uint8, honouring row padding (``step``)."""
    if msg.encoding != "rgb8":
        raise InputError(f"image encoding {msg.encoding!r} is not supported here (rgb8 only)")
    rows = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)
    return rows[:, :msg.width * 3].reshape(msg.height, msg.width, 3)


def _pose_vector(msg) -> np.ndarray:
    p, q = msg.pose.position, msg.pose.orientation
    return pose_to_vector(np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]))


def read_pushes(bag: str | Path, topics: Topics = Topics()) -> list[RecordedPush]:
    """Every push between a "start" and an "end" event, with images, states and actions."""
    bag = Path(bag)
    wanted = {topics.image, topics.pose, topics.command, topics.events}
    images, states, actions, events = {}, {}, {}, []
    try:
        with AnyReader([bag]) as reader:
            found = {c.topic for c in reader.connections}
            missing = sorted(wanted - found)
            if missing:
                raise InputError(f"bag {bag} lacks topic(s) {missing}; it has {sorted(found)}")
            connections = [c for c in reader.connections if c.topic in wanted]
            for connection, stamp, raw in reader.messages(connections=connections):
                msg = reader.deserialize(raw, connection.msgtype)
                if connection.topic == topics.image:
                    images[stamp] = image_to_array(msg)
                elif connection.topic == topics.pose:
                    states[stamp] = _pose_vector(msg)
                elif connection.topic == topics.command:
                    actions[stamp] = _pose_vector(msg)
                else:
                    events.append((stamp, json.loads(msg.data)))
    except ReaderError as error:
        raise InputError(f"bag {bag} cannot be read: {error}") from error
    pushes, start = [], None
    for stamp, event in events:
        if event["event"] == "start":
            start = stamp
        elif event["event"] == "end" and start is not None:
            stamps = np.array(sorted(t for t in actions if start <= t <= stamp))
            pushes.append(RecordedPush(event["push"], event["motion"], stamps,
                                       np.stack([images[t] for t in stamps]),
                                       np.stack([states[t] for t in stamps]),
                                       np.stack([actions[t] for t in stamps])))
            start = None
    return pushes
