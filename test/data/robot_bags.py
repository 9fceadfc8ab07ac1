"""Bags written the way real robots record them, for the converter and inspect tests.

``write_arm_bag``: an arm recorded as such a driver stack does, pushes without markers: /tf_static
(world -> base_link, tool0 -> tcp), /tf at 100 Hz (base_link -> tool0), 200 Hz joint states, a 30 Hz
PNG CompressedImage camera, and /target_pose (PoseStamped, in base_link) only while pushing, 1 cm
ahead of the tcp along x. Optionally a camera that loses frames, or alternates between two image
sizes. The other writers:

A TF arm: /tf_static (base_link -> shoulder, fixed) and /tf (shoulder -> tool0 at 100 Hz); a joint
arm: JointState at 500 Hz (names in the driver's order, not the mapping's) and commanded joint
positions at 100 Hz. Both: a 30 Hz CompressedImage camera (PNG), no push markers, header stamps
jittered, receive times 5-40 ms after the header stamps, messages written in receive order.
Everything encodes its own time: the image's red and green channels hold its header stamp in
milliseconds, the tool moves along x and turns about z at constant speeds, the joints move
linearly, so a test can check exactly which time each converted frame and state came from.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
START = 1_767_225_600 * 10**9
SHOULDER = np.array([0.1, 0.0, 0.4])          # base_link -> shoulder, fixed
JOINTS = ["wrist", "elbow", "shoulder"]          # the driver's order
JOINT_RATES = {"shoulder": 0.2, "elbow": -0.1, "wrist": 0.3}   # rad/s


def tool_position(t: np.ndarray) -> np.ndarray:
    """shoulder -> tool0 at time t (s after the start): along x at 5 cm/s."""
    t = np.asarray(t, dtype=float)
    return np.stack([0.3 + 0.05 * t, 0.02 * np.ones_like(t), -0.3 * np.ones_like(t)], axis=-1)


def tool_yaw(t: np.ndarray) -> np.ndarray:
    return 0.1 * np.asarray(t, dtype=float)      # rad, about z, at a constant rate


def tool_quaternion(t: np.ndarray) -> np.ndarray:
    """Pointing down (a half turn about x) after turning by yaw(t) about z: x, y, z, w."""
    half = tool_yaw(t) / 2
    down = np.array([1.0, 0.0, 0.0, 0.0])
    turn = np.stack([np.zeros_like(half), np.zeros_like(half), np.sin(half), np.cos(half)], axis=-1)
    # turn * down (Hamilton product): z-rotation applied after pointing down
    x1, y1, z1, w1 = np.moveaxis(turn, -1, 0)
    x2, y2, z2, w2 = down
    return np.stack([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2], axis=-1)


def joint_values(t: np.ndarray, names: list[str]) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    return np.stack([0.5 + JOINT_RATES[n] * t for n in names], axis=-1)


def time_image(ms: int, size: tuple[int, int] = (48, 64)) -> np.ndarray:
    """An image that holds its time in milliseconds in its red (high byte) and green (low byte)."""
    image = np.zeros((*size, 3), dtype=np.uint8)
    image[..., 0], image[..., 1], image[..., 2] = ms // 256, ms % 256, 90
    return image


def image_time_ms(image: np.ndarray) -> int:
    return int(image[..., 0].astype(int).mean().round()) * 256 + int(image[..., 1].astype(int).mean().round())


def _header(ns: int, frame: str):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id=frame)


def _transform(ns: int, parent: str, child: str, position, quaternion):
    return T["geometry_msgs/msg/TransformStamped"](
        header=_header(ns, parent), child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=float(position[0]), y=float(position[1]),
                                                       z=float(position[2])),
            rotation=T["geometry_msgs/msg/Quaternion"](x=float(quaternion[0]), y=float(quaternion[1]),
                                                       z=float(quaternion[2]), w=float(quaternion[3]))))


def _camera(t: float, ns: int):
    buffer = io.BytesIO()
    Image.fromarray(time_image(round((ns - START) / 1e6))).save(buffer, format="PNG")
    return T["sensor_msgs/msg/CompressedImage"](header=_header(ns, "camera"), format="png",
                                                data=np.frombuffer(buffer.getvalue(), dtype=np.uint8))


def _write(path: Path, storage: str, messages: list) -> Path:
    """(receive ns, topic, type, message) rows into a bag, in receive order, as a recorder writes them."""
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connections = {}
        for _, topic, msgtype, _ in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=TS)
        for receive, topic, msgtype, message in sorted(messages, key=lambda m: m[0]):
            writer.write(connections[topic], receive, TS.serialize_cdr(message, msgtype))
    return path


def write_robot_bag(path: Path, kind: str, seconds: float = 4.0, storage: str = "mcap", seed: int = 0,
                    camera_gap: tuple[float, float] | None = None) -> Path:
    """kind "tf" or "joints"; ``camera_gap`` (s) drops the camera frames in that span."""
    rng = np.random.default_rng(seed)
    messages = []  # (receive_ns, topic, msgtype, message)

    def add(topic: str, msgtype: str, ns: int, message) -> None:
        messages.append((ns + int(rng.uniform(5e6, 40e6)), topic, msgtype, message))

    for k in range(int(seconds * 30) + 1):
        t = k / 30 + rng.uniform(-0.004, 0.004)
        if camera_gap and camera_gap[0] <= t <= camera_gap[1]:
            continue
        ns = START + round(max(t, 0.0) * 1e9)
        add("/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", ns, _camera(t, ns))
    if kind == "tf":
        static = T["tf2_msgs/msg/TFMessage"](transforms=[_transform(START, "base_link", "shoulder", SHOULDER,
                                                                    [0.0, 0.0, 0.0, 1.0])])
        messages.append((START, "/tf_static", "tf2_msgs/msg/TFMessage", static))
        for k in range(int(seconds * 100) + 1):
            t = k / 100 + rng.uniform(-0.001, 0.001)
            ns = START + round(max(t, 0.0) * 1e9)
            t = (ns - START) / 1e9
            add("/tf", "tf2_msgs/msg/TFMessage", ns, T["tf2_msgs/msg/TFMessage"](
                transforms=[_transform(ns, "shoulder", "tool0", tool_position(t), tool_quaternion(t))]))
    else:
        for k in range(int(seconds * 500) + 1):
            ns = START + round(k / 500 * 1e9 + rng.uniform(-2e5, 2e5))
            t = (ns - START) / 1e9
            add("/joint_states", "sensor_msgs/msg/JointState", ns, T["sensor_msgs/msg/JointState"](
                header=_header(ns, ""), name=JOINTS, position=joint_values(t, JOINTS),
                velocity=np.zeros(0), effort=np.zeros(0)))
        for k in range(int(seconds * 100) + 1):
            ns = START + round(k / 100 * 1e9)
            t = (ns - START) / 1e9
            names = ["shoulder", "elbow", "wrist"]
            add("/joint_commands", "sensor_msgs/msg/JointState", ns, T["sensor_msgs/msg/JointState"](
                header=_header(ns, ""), name=names, position=joint_values(t + 0.1, names),
                velocity=np.zeros(0), effort=np.zeros(0)))
    return _write(path, storage, messages)


WORLD_TO_BASE = np.array([0.1, 0.0, 0.0])
TOOL_TO_TCP = np.array([0.0, 0.0, 0.05])         # along the tool's z, which points down: tcp is 5 cm below
DOWN = np.array([1.0, 0.0, 0.0, 0.0])
PUSHES = ((0.5, 2.5), (4.0, 6.0))                 # seconds; the arm holds still between them
LEAD = 0.01                                       # the target leads the tcp along x, metres


def pushed_seconds(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    return sum(np.clip(t - a, 0.0, b - a) for a, b in PUSHES)


def tcp_in_base(t: np.ndarray) -> np.ndarray:
    """The tcp's position in base_link at time t: along x at 5 cm/s while pushing."""
    u = pushed_seconds(t)
    return np.stack([0.4 + 0.05 * u, np.zeros_like(u), np.full_like(u, 0.2) - TOOL_TO_TCP[2]], axis=-1)


def write_arm_bag(path: Path, seconds: float = 6.5, storage: str = "mcap", seed: int = 0, drop: float = 0.0,
                  odd_sizes: bool = False, target_frame: str = "base_link") -> Path:
    """The arm of the module docstring. ``drop``: the fraction of camera frames lost (seeded); ``odd_sizes``:
    every second image is 120x96 instead of 160x128; ``target_frame``: what /target_pose says it is in."""
    rng = np.random.default_rng(seed)
    messages = []

    def add(topic: str, msgtype: str, ns: int, message) -> None:
        messages.append((ns + int(rng.uniform(3e6, 20e6)), topic, msgtype, message))

    statics = [_transform(START, "tool0", "tcp", TOOL_TO_TCP, [0.0, 0.0, 0.0, 1.0]),
               _transform(START, "world", "base_link", WORLD_TO_BASE, [0.0, 0.0, 0.0, 1.0])]
    messages.append((START, "/tf_static", "tf2_msgs/msg/TFMessage", T["tf2_msgs/msg/TFMessage"](transforms=statics)))
    for k in range(int(seconds * 30) + 1):
        ns = START + round((k / 30 + rng.uniform(-0.002, 0.002)) * 1e9) if k else START
        if rng.random() < drop:
            continue
        size = (96, 120) if odd_sizes and k % 2 else (128, 160)
        buffer = io.BytesIO()
        Image.fromarray(time_image(round((ns - START) / 1e6), size)).save(buffer, format="PNG")
        add("/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", ns, T[
            "sensor_msgs/msg/CompressedImage"](header=_header(ns, "camera_color_optical_frame"), format="png",
                                              data=np.frombuffer(buffer.getvalue(), dtype=np.uint8)))
    for k in range(int(seconds * 100) + 1):
        ns = START + round(k / 100 * 1e9)
        t = (ns - START) / 1e9
        add("/tf", "tf2_msgs/msg/TFMessage", ns, T["tf2_msgs/msg/TFMessage"](
            transforms=[_transform(ns, "base_link", "tool0", tcp_in_base(t) + TOOL_TO_TCP, DOWN)]))  # tcp 5 cm below
    names = [f"joint_{i}" for i in range(1, 7)]
    for k in range(int(seconds * 200) + 1):
        ns = START + round(k / 200 * 1e9)
        u = pushed_seconds((ns - START) / 1e9)
        add("/joint_states", "sensor_msgs/msg/JointState", ns, T["sensor_msgs/msg/JointState"](
            header=_header(ns, ""), name=names, position=0.1 * np.arange(6) + 0.02 * u, velocity=np.zeros(0),
            effort=np.zeros(0)))
    for a, b in PUSHES:
        for k in range(int((b - a) * 30) + 1):
            ns = START + round((a + k / 30) * 1e9)
            t = (ns - START) / 1e9
            position = tcp_in_base(t) + [LEAD, 0.0, 0.0]
            add("/target_pose", "geometry_msgs/msg/PoseStamped", ns, T["geometry_msgs/msg/PoseStamped"](
                header=_header(ns, target_frame), pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=position[0], y=position[1], z=position[2]),
                    orientation=T["geometry_msgs/msg/Quaternion"](*DOWN))))
    return _write(path, storage, messages)


def mapping_file(path: Path, kind: str) -> Path:
    """The robot mapping of these bags: the shipped layouts with this bag's names."""
    camera = "camera: {topic: /camera/color/image_raw/compressed, type: sensor_msgs/msg/CompressedImage}\n"
    if kind == "tf":
        text = camera + "state: {source: tf, parent: base_link, child: tool0}\naction: {source: next_state}\n"
    else:
        text = camera + ("state: {source: joints, topic: /joint_states, joints: [shoulder, elbow, wrist]}\n"
                         "action: {source: joints, topic: /joint_commands}\n")
    path.write_text(text)
    return path


def rerecord(bag: Path, out: Path, storage: str, delay_ns: int = 3_000_000_000, seed: int = 1,
             strip_event_stamps: bool = False, drop_images: float = 0.0) -> Path:
    """What `ros2 bag play` + `ros2 bag record` do: the same serialised messages (header stamps kept), new
    receive times (a later wall clock, with delivery jitter). ``strip_event_stamps`` makes the events look
    like those of recorders that do not stamp them; ``drop_images``, the fraction of camera messages a lossy
    transport loses on the way to the recorder."""
    import json

    from rosbags.highlevel import AnyReader

    rng = np.random.default_rng(seed)
    with AnyReader([bag]) as reader:
        rows = [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in reader.messages()]
        types = {c.topic: c.msgtype for c in reader.connections}
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(out, version=9, storage_plugin=plugin) as writer:
        connections = {topic: writer.add_connection(topic, msgtype, typestore=TS) for topic, msgtype in types.items()}
        received = []
        for topic, msgtype, t, raw in rows:
            if "Image" in msgtype and rng.random() < drop_images:
                continue
            if strip_event_stamps and msgtype == "std_msgs/msg/String":
                event = json.loads(TS.deserialize_cdr(raw, msgtype).data)
                event.pop("stamp_ns", None)
                raw = bytes(TS.serialize_cdr(T["std_msgs/msg/String"](data=json.dumps(event)), msgtype))
            received.append((t + delay_ns + int(rng.uniform(0, 2e6)), topic, raw))
        for t, topic, raw in sorted(received, key=lambda r: r[0]):
            writer.write(connections[topic], t, raw)
    return out
