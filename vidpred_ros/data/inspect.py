"""`vidpred inspect BAG...`: what a recording holds, and a robot mapping that would convert it.

Per topic: type, count, rate (from the median header-stamp period), gaps (periods
over three times the median), and the offset of the receive time after the
header stamp. Streams are classified by type and name (camera, state, command,
events, TF frames, joint states), and a mapping for ``vidpred bag2shards --robot``
and the node is suggested. Only header stamps are read for most messages (from
the CDR bytes); TF and joint-state messages are deserialised for their frames and
joint names, up to a bounded number per topic.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from rosbags.highlevel import AnyReader

from vidpred_ros.data.cdr import header_stamp_ns, pose_stamped
from vidpred_ros.errors import InputError
from vidpred_ros.robot.mapping import (
    EVENT_TYPE,
    IMAGE_TYPES,
    JOINT_TYPE,
    POSE_TYPE,
    TF_TYPE,
)
from vidpred_ros.robot.messages import tf_transforms

#: Message types whose first field is a std_msgs/Header.
HEADER_TYPES = (*IMAGE_TYPES, POSE_TYPE, JOINT_TYPE, "sensor_msgs/msg/CameraInfo", "geometry_msgs/msg/TwistStamped",
                "geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/TransformStamped")
DESERIALISED_PER_TOPIC = 2_000
COMMAND_WORDS = ("command", "target", "goal", "desired", "setpoint", "cmd")


@dataclass(frozen=True)
class TopicSummary:
    topic: str
    type: str
    count: int
    rate_hz: float | None = None
    largest_gap_s: float | None = None
    gaps: int | None = None                      # periods over 3x the median
    receive_minus_header_ms: dict[str, float] | None = None   # median, min, max
    role: str | None = None                      # camera, state, command, events, tf, joints
    frames: tuple[str, ...] | None = None        # TF: "parent -> child"
    joints: tuple[str, ...] | None = None
    frame_id: str | None = None                  # PoseStamped: the frame its poses are stamped in


@dataclass(frozen=True)
class BagSummary:
    bag: str
    messages: int
    duration_s: float
    topics: tuple[TopicSummary, ...]
    suggested_mapping: str                       # YAML


def _role(topic: str, msgtype: str) -> str | None:
    name = topic.lower()
    if msgtype in IMAGE_TYPES:
        return "camera"
    if msgtype == TF_TYPE:
        return "tf"
    if msgtype in (POSE_TYPE, JOINT_TYPE):
        kind = "command" if any(word in name for word in COMMAND_WORDS) else "state"
        return kind if msgtype == POSE_TYPE else f"joint {kind}"
    if msgtype == EVENT_TYPE and "event" in name:
        return "events"
    return None


def _timing(stamps: np.ndarray) -> dict:
    if stamps.size < 2:
        return {}
    periods = np.diff(np.sort(stamps)) / 1e9
    median = float(np.median(periods))
    return {"rate_hz": 1.0 / median if median > 0 else None, "largest_gap_s": float(periods.max()),
            "gaps": int((periods > 3 * median).sum()) if median > 0 else 0}


def inspect_bag(bag: str | Path) -> BagSummary:
    bag = Path(bag)
    if not bag.exists():
        raise InputError(f"bag {bag} does not exist")
    try:
        with AnyReader([bag]) as reader:
            return _inspect(bag, reader)
    except InputError:
        raise
    except Exception as error:  # rosbags raises many types on corrupt files
        raise InputError(f"bag {bag} cannot be read: {type(error).__name__}: {error}") from error


def _inspect(bag: Path, reader: AnyReader) -> BagSummary:
    by_topic: dict[str, list] = {}
    for connection in reader.connections:
        by_topic.setdefault(connection.topic, []).append(connection)
    summaries = []
    for topic, connections in sorted(by_topic.items()):
        msgtype = connections[0].msgtype
        received, headers, frames, joints, frame_ids = [], [], set(), None, set()
        for index, (_, timestamp, raw) in enumerate(reader.messages(connections=connections)):
            received.append(timestamp)
            if msgtype in HEADER_TYPES:
                headers.append(header_stamp_ns(raw))
            if msgtype == POSE_TYPE and index < DESERIALISED_PER_TOPIC:
                frame_ids.add(pose_stamped(raw)[3])
            elif msgtype == TF_TYPE and index < DESERIALISED_PER_TOPIC:
                transforms = tf_transforms(reader.deserialize(raw, msgtype))
                frames.update(f"{parent} -> {child}" for parent, child, *_ in transforms)
                headers.extend(stamp for _, _, stamp, *_ in transforms[:1])
            if msgtype == JOINT_TYPE and joints is None:
                joints = tuple(reader.deserialize(raw, msgtype).name)
        received = np.array(received, dtype=np.int64)
        stamps = np.array(headers, dtype=np.int64) if headers else received
        offset = None
        if msgtype in HEADER_TYPES and received.size:
            delta = (received - stamps) / 1e6
            offset = {"median": float(np.median(delta)), "min": float(delta.min()), "max": float(delta.max())}
        summaries.append(TopicSummary(topic, msgtype, int(received.size), **_timing(stamps),
                                      receive_minus_header_ms=offset, role=_role(topic, msgtype),
                                      frames=tuple(sorted(frames)) or None, joints=joints,
                                      frame_id=", ".join(sorted(frame_ids)) or None))
    start, end = reader.start_time, reader.end_time
    return BagSummary(str(bag), int(reader.message_count), (end - start) / 1e9 if reader.message_count else 0.0,
                      tuple(summaries), suggest_mapping(summaries))


def suggest_mapping(topics: list[TopicSummary]) -> str:
    """A robot mapping YAML for the streams found; comments say what to check."""
    def first(role: str) -> TopicSummary | None:
        found = [t for t in topics if t.role == role]
        return max(found, key=lambda t: t.count) if found else None

    camera, state, command = first("camera"), first("state"), first("command")
    joints, joint_command, tf, events = first("joint state"), first("joint command"), first("tf"), first("events")
    lines = []
    if camera is None:
        lines.append("camera: {topic: TODO, type: sensor_msgs/msg/Image}   # no image topic found")
    else:
        lines.append(f"camera: {{topic: {camera.topic}, type: {camera.type}}}")
    command_frame = command.frame_id if command is not None else None
    edges = [e.split(" -> ") for t in topics if t.frames for e in t.frames]
    up = {c: p for p, c in edges}

    def ancestors(frame: str) -> list[str]:
        out = [frame]
        while out[-1] in up and len(out) <= 64:
            out.append(up[out[-1]])
        return out

    if state is not None:
        # The vectors in the commands' frame: what a planner sends is then what the robot takes.
        frame = f", frame: {command_frame}" if command_frame and command_frame != state.frame_id and \
            (state.frame_id in ancestors(command_frame) or command_frame in ancestors(state.frame_id or "")
             or set(ancestors(command_frame)) & set(ancestors(state.frame_id or ""))) else ""
        lines.append(f"state: {{source: pose, topic: {state.topic}{frame}}}")
    elif tf is not None:
        children, parents = {c for _, c in edges}, {p for p, _ in edges}
        roots, leaves = sorted(parents - children) or ["base_link"], sorted(children - parents) or ["tool0"]
        tool = leaves[-1]
        # The commands' frame where it is above the tool: state and actions in one frame without a transform.
        parent = command_frame if command_frame in ancestors(tool)[1:] else roots[0]
        why = "the commands' frame" if parent == command_frame else "the tree's root"
        lines.append(f"state: {{source: tf, parent: {parent}, child: {tool}}}   "
                     f"# TODO: the tool frame (leaves: {leaves}); parent: {why}")
    elif joints is not None:
        lines.append(f"state: {{source: joints, topic: {joints.topic}, joints: {list(joints.joints or [])}}}")
    else:
        lines.append("state: {source: pose, topic: TODO}   # no pose, TF or joint-state topic found")
    if command is not None and (state is not None or tf is not None):
        lines.append(f"action: {{source: pose, topic: {command.topic}}}")
    elif joint_command is not None and joints is not None and state is None and tf is None:
        lines.append(f"action: {{source: joints, topic: {joint_command.topic}}}")
    else:
        lines.append("action: {source: next_state}   # no command stream found: the next measured state")
    if events is not None:
        lines.append(f"events: {events.topic}")
    todo = any("TODO" in line for line in lines)
    lines.insert(0, "# Suggested by vidpred inspect: " + ("fill in what is marked TODO, then check the rest"
                                                           if todo else "check it against your robot") +
                 " before converting.")
    text = "\n".join(lines) + "\n"
    yaml.safe_load(text)  # what we suggest must at least parse
    return text
