"""Simulated pushes recorded into real rosbag2 files, as a robot driver would publish them.

Topics (names configurable through ``Topics``):

| topic | type | rate |
|---|---|---|
| /camera/image_raw | sensor_msgs/msg/Image, rgb8 | 10 Hz during a motion, one still between |
| /camera/camera_info | sensor_msgs/msg/CameraInfo | with every image |
| /gripper/pose | geometry_msgs/msg/PoseStamped, measured | with every image |
| /gripper/commanded_pose | geometry_msgs/msg/PoseStamped, commanded | with every motion image |
| /push/event | std_msgs/msg/String, JSON | at each still, motion start and end |
| /joint_states, /joint_commands | sensor_msgs/msg/JointState | ``--joint-states``: as the two poses |

Push boundaries: ``{"event": "still" | "start" | "end", "stamp_ns": t, "push": i,
"motion": "push" | "sweep", "objects": "seen" | "novel"}``; a "start" is stamped
with the motion's first frame, an "end" with its last. With ``--physics random`` the
events also carry ``"physics"``: each object's mass, friction and centre of mass
for that push (``sim.scene.HiddenPhysics``), which no other topic shows. Bags are written with
``rosbags`` (``vidpred_ros.bagfile``: Jazzy typestore, bag version 9) into a
temporary folder that is renamed into place when complete.
"""

from __future__ import annotations

import json
import multiprocessing
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
from rosbags.rosbag2 import Writer
from tqdm import tqdm

from vidpred_ros.bagfile import STORAGES, TYPESTORE, StagedBag
from vidpred_ros.errors import InputError
from vidpred_ros.options import check, option
from vidpred_ros.robot.messages import rgb_to_image_fields
from vidpred_ros.robot.motions import MOTIONS, plan_motion
from vidpred_ros.sim.camera import CameraSetup, camera_info_fields
from vidpred_ros.sim.scene import (
    FRAME_RATE_HZ,
    JOINT_NAMES,
    OBJECT_SETS,
    PHYSICS,
    PUSH_BOX,
    Frame,
    HiddenPhysics,
    PushScene,
    SceneOptions,
)
from vidpred_ros.topics import Topics

#: Stamps start here (2026-01-01T00:00:00Z), so bags of the same seed are identical.
START_NS = 1_767_225_600 * 10**9
SCENE_GAP_S = 2.0
MAX_HOVER_WAIT = 10  # frames (1 s)


@dataclass
class PushRecord:
    """One motion: the still image before it and its 10 Hz frames (times from the scene start)."""

    index: int
    motion: str
    still: Frame
    frames: list[Frame]
    physics: list[HiddenPhysics] | None = None  # physics="random": each object's, for this motion


@dataclass(frozen=True)
class SceneJob:
    seed: int
    scene_index: int
    first_push: int
    pushes: int
    options: SceneOptions = field(default_factory=SceneOptions)
    pace_changes: float = 0.0  # fraction of motions that hold still and change speed mid-contact
    hover_waits: float = 0.0   # fraction of motions that wait at the hover point before descending
    stops: float = 0.0         # fraction of motions that stop and restart mid-contact
    #: Which of the scene's physics="random" draws: jobs that differ only here have the same objects,
    #: motions and commands, and different hidden physics (the spread of the true outcomes).
    physics_draw: int = 0


def simulate_scene(job: SceneJob, play: Callable[[PushScene, np.ndarray], list[Frame]] = PushScene.record
                   ) -> list[PushRecord]:
    """Run the pushes of one scene (one set of objects). A pure function of the job.

    ``play`` commands one motion's waypoints and returns its frames; another than ``PushScene.record`` may
    command something else (``apps.counterfactuals``).
    """
    seed = int(np.random.SeedSequence([job.seed, job.scene_index]).generate_state(1)[0])
    scene = PushScene(seed, job.options)
    # Hidden physics from a generator of its own: everything else a scene draws stays as it was.
    physics_rng = np.random.default_rng([job.seed, job.scene_index, job.physics_draw, 1])
    try:
        records = []
        for n in range(job.pushes):
            physics = scene.draw_hidden_physics(physics_rng) if job.options.physics == "random" else None
            still = scene.observe()
            motion = MOTIONS[int(scene.rng.integers(len(MOTIONS)))]
            # Drawn only when asked for, so that bags of a seed without pace changes stay as they were.
            paced = job.pace_changes > 0 and bool(scene.rng.random() < job.pace_changes)
            wait = 0
            if job.hover_waits > 0 and scene.rng.random() < job.hover_waits:
                wait = int(scene.rng.integers(1, MAX_HOVER_WAIT + 1))
            stops = job.stops > 0 and bool(scene.rng.random() < job.stops)
            waypoints = plan_motion(motion, scene.rng, PUSH_BOX, paced, wait, FRAME_RATE_HZ, stops)
            scene.approach(waypoints[0])  # from out of view to the hover point, not recorded
            frames = play(scene, waypoints)
            scene.retract()
            records.append(PushRecord(job.first_push + n, motion, still, frames, physics))
        return records
    finally:
        scene.close()


def map_in_order(function: Callable[[Any], Any], jobs: list, workers: int) -> Iterator[Any]:
    """``map`` over scene jobs, in ``workers`` spawned processes if more than one; in order either way,
    so that what is made of the results does not depend on ``workers``."""
    if workers == 1:
        yield from map(function, jobs)
        return
    pool = multiprocessing.get_context("spawn").Pool(workers)
    try:
        yield from pool.imap(function, jobs)
    finally:
        pool.terminate()


def _stamp(ns: int) -> Any:
    return TYPESTORE.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(ns: int, frame_id: str) -> Any:
    return TYPESTORE.types["std_msgs/msg/Header"](stamp=_stamp(ns), frame_id=frame_id)


def image_message(image: np.ndarray, ns: int, frame_id: str) -> Any:
    return TYPESTORE.types["sensor_msgs/msg/Image"](header=_header(ns, frame_id), **rgb_to_image_fields(image))


def camera_info_message(camera: CameraSetup, ns: int, frame_id: str) -> Any:
    types = TYPESTORE.types
    return types["sensor_msgs/msg/CameraInfo"](
        header=_header(ns, frame_id), **camera_info_fields(camera), binning_x=0, binning_y=0,
        roi=types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def pose_message(position: np.ndarray, orientation: np.ndarray, ns: int, frame_id: str) -> Any:
    types = TYPESTORE.types
    return types["geometry_msgs/msg/PoseStamped"](
        header=_header(ns, frame_id),
        pose=types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=float(position[0]), y=float(position[1]),
                                                      z=float(position[2])),
            orientation=types["geometry_msgs/msg/Quaternion"](x=float(orientation[0]), y=float(orientation[1]),
                                                              z=float(orientation[2]), w=float(orientation[3]))))


def joint_message(positions: np.ndarray, ns: int, frame_id: str) -> Any:
    return TYPESTORE.types["sensor_msgs/msg/JointState"](
        header=_header(ns, frame_id), name=list(JOINT_NAMES), position=np.asarray(positions, np.float64),
        velocity=np.zeros(0), effort=np.zeros(0))


class BagRecorder:
    """Writes PushRecords in order; scenes follow each other on one clock."""

    def __init__(self, writer: Writer, topics: Topics, camera: CameraSetup, objects: str, joints: bool = False):
        self.writer, self.topics, self.camera, self.objects, self.joints = writer, topics, camera, objects, joints
        types = {topics.image: "sensor_msgs/msg/Image", topics.camera_info: "sensor_msgs/msg/CameraInfo",
                 topics.pose: "geometry_msgs/msg/PoseStamped", topics.command: "geometry_msgs/msg/PoseStamped",
                 topics.events: "std_msgs/msg/String"}
        if joints:
            types.update({topics.joints: "sensor_msgs/msg/JointState",
                          topics.joint_command: "sensor_msgs/msg/JointState"})
        if len(types) != (7 if joints else 5):
            raise InputError(f"topic names must differ, got {topics}")
        self.connections = {topic: writer.add_connection(topic, msgtype, typestore=TYPESTORE)
                            for topic, msgtype in types.items()}
        self.offset_ns = START_NS
        self.frames_written = 0

    def _write(self, topic: str, ns: int, message: Any) -> None:
        connection = self.connections[topic]
        self.writer.write(connection, ns, TYPESTORE.serialize_cdr(message, connection.msgtype))

    def _event(self, ns: int, event: str, record: PushRecord) -> None:
        # The event carries its own stamp: std_msgs/String has no header, and a re-recorded bag replaces
        # the receive times that would otherwise time it.
        fields = {"event": event, "stamp_ns": ns, "push": record.index, "motion": record.motion,
                  "objects": self.objects}
        if record.physics is not None:
            fields["physics"] = [p.to_dict() for p in record.physics]
        text = json.dumps(fields)
        self._write(self.topics.events, ns, TYPESTORE.types["std_msgs/msg/String"](data=text))

    def _frame(self, frame: Frame, ns: int, commanded: bool) -> None:
        t = self.topics
        self._write(t.image, ns, image_message(frame.image, ns, t.camera_frame))
        self._write(t.camera_info, ns, camera_info_message(self.camera, ns, t.camera_frame))
        self._write(t.pose, ns, pose_message(frame.tool_position, frame.tool_orientation, ns, t.base_frame))
        if commanded:
            self._write(t.command, ns, pose_message(frame.command_position, frame.command_orientation, ns,
                                                    t.base_frame))
        if self.joints:
            self._write(t.joints, ns, joint_message(frame.joint_positions, ns, t.base_frame))
            if commanded:
                self._write(t.joint_command, ns, joint_message(frame.command_joints, ns, t.base_frame))
        self.frames_written += 1

    def write_scene(self, records: list[PushRecord]) -> None:
        last = self.offset_ns
        for record in records:
            still_ns = self.offset_ns + round(record.still.time_s * 1e9)
            self._frame(record.still, still_ns, commanded=False)
            self._event(still_ns, "still", record)
            for n, frame in enumerate(record.frames):
                ns = self.offset_ns + round(frame.time_s * 1e9)
                if n == 0:
                    self._event(ns, "start", record)
                self._frame(frame, ns, commanded=True)
                last = ns
            self._event(last, "end", record)
        self.offset_ns = last + round(SCENE_GAP_S * 1e9)


@dataclass(frozen=True)
class SimulationOptions:
    pushes: int = option(help="motions to record", low=1)
    objects: str = option("seen", "object set", choices=tuple(OBJECT_SETS))
    seed: int = option(0, "everything random is a function of it", low=0)
    storage: str = option("mcap", "rosbag2 storage plugin", choices=tuple(STORAGES))
    workers: int = option(1, "scenes simulated in parallel (the bag does not depend on it)", low=1)
    image_size: str = option("160x128", "camera resolution WIDTHxHEIGHT (640x512 works)")
    num_objects: int = option(6, "objects in the bin", low=1)
    pushes_per_scene: int = option(5, "motions before the bin is refilled with new objects", low=1)
    compress: bool = option(False, "zstd compression (mcap chunks / sqlite3 messages)")
    pace_changes: float = option(0.0, "fraction of motions that hold still for 3-8 frames and change speed "
                                      "mid-contact, so that the commands, not the context, say how the scene "
                                      "moves", low=0.0, high=1.0)
    hover_waits: float = option(0.0, f"fraction of motions that wait 1-{MAX_HOVER_WAIT} frames at the hover "
                                     "point before descending, so that the commands, not the first frames, say "
                                     "when the arm goes down", low=0.0, high=1.0)
    stops: float = option(0.0, "fraction of motions that stop 1-3 times mid-contact, holding 5-20 frames each, "
                               "then go on: windows in which a held command holds the scene", low=0.0, high=1.0)
    physics: str = option("scene", "scene: mass and friction drawn per scene; random: each object's mass, "
                                   "friction and centre of mass drawn again for every push (docs/simulation.md)",
                          choices=PHYSICS)
    joint_states: bool = option(False, "also record the arm's 7 joint angles, measured and commanded "
                                       "(sensor_msgs/JointState; the sim_joints robot mapping reads them)")

    def __post_init__(self) -> None:
        check(self)
        _ = self.camera_size  # validates the text

    def scene_jobs(self) -> list[SceneJob]:
        """The scenes these options record, in order."""
        width, height = self.camera_size
        scene_options = SceneOptions(objects=self.objects, num_objects=self.num_objects,
                                     camera=CameraSetup(width=width, height=height), physics=self.physics)
        PushScene.check_options(scene_options)
        return [SceneJob(self.seed, scene_index, first, min(self.pushes_per_scene, self.pushes - first),
                         scene_options, self.pace_changes, self.hover_waits, self.stops)
                for scene_index, first in enumerate(range(0, self.pushes, self.pushes_per_scene))]

    @property
    def camera_size(self) -> tuple[int, int]:
        try:
            width, height = (int(v) for v in self.image_size.lower().split("x"))
        except ValueError:
            raise InputError(f"image_size must look like WIDTHxHEIGHT (e.g. 160x128), got {self.image_size!r}") \
                from None
        if not (16 <= width <= 4096 and 16 <= height <= 4096):
            raise InputError(f"image_size must be between 16 and 4096 pixels a side, got {self.image_size!r}")
        return width, height


def simulate(out: Path, options: SimulationOptions, topics: Topics = Topics(), progress: bool = True) -> dict[str, Any]:
    """Simulate ``options.pushes`` motions and record them into the rosbag2 folder ``out``.

    ``compress`` uses zstd: chunk compression inside mcap ("storage" mode), or
    per-message compression with sqlite3, as ``ros2 bag record`` would.
    """
    out = Path(out)
    o = options
    if out.exists():
        raise InputError(f"output bag {out} already exists; choose a new path or remove it")
    jobs = o.scene_jobs()
    camera = jobs[0].options.camera
    start = time.perf_counter()
    bar = tqdm(total=o.pushes, unit="push", desc=f"simulate {out.name}", disable=not progress)
    try:
        with StagedBag(out, o.storage, o.compress) as writer:
            recorder = BagRecorder(writer, topics, camera, o.objects, o.joint_states)
            for records in map_in_order(simulate_scene, jobs, o.workers):
                recorder.write_scene(records)
                bar.update(len(records))
    finally:
        bar.close()
    seconds = time.perf_counter() - start
    return {"bag": str(out), "storage": o.storage, "pushes": o.pushes, "objects": o.objects, "physics": o.physics,
            "seed": o.seed,
            "workers": o.workers, "image_size": f"{camera.width}x{camera.height}",
            "frames": recorder.frames_written, "seconds": seconds,
            "pushes_per_minute": 60 * o.pushes / seconds, "frames_per_s": recorder.frames_written / seconds}
