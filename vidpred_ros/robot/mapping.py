"""A robot mapping: which streams are the camera, the state and the action, and the vector layout.

One YAML file (``config/robots/NAME.yaml``, or your own) is read
by the converter and by the predictor node, so training and serving build the
same vectors from the same streams:

```yaml
camera: {topic: /camera/image_raw, type: sensor_msgs/msg/Image}     # or .../CompressedImage
state:  {source: pose, topic: /gripper/pose}                        # a geometry_msgs/PoseStamped
#       {source: pose, topic: /gripper/pose, frame: world}          # vectors in this frame (through /tf)
#       {source: tf, parent: base_link, child: tool0}               # /tf + /tf_static, composed
#       {source: joints, topic: /joint_states, joints: [j1, j2]}    # sensor_msgs/JointState, by name
action: {source: pose, topic: /gripper/commanded_pose}              # or joints (topic, the state's joints),
#       {source: next_state}                                        # or the next measured state
events: /push/event                                                 # optional push markers
```

Vectors: ``pose`` and ``tf`` sources give the 5-D ``[x, y, z, pitch, yaw]`` of
``vidpred_ros.robot.vectors`` (metres, radians); ``joints`` gives the named joints'
positions in the listed order (radians, or metres for joints listed under
``prismatic``). The model's state and action dimensions follow.

Frames: state and action poses are vectors in one frame, the state's (its ``parent``
for ``tf``; for ``pose`` its ``frame``, or the frame its messages are stamped in).
A PoseStamped stream stamped in another frame is transformed into it through the
bag's (or the robot's) /tf and /tf_static, or refused naming both frames.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import yaml

from vidpred_ros import assets, typed_json
from vidpred_ros.errors import InputError
from vidpred_ros.robot.vectors import POSE_FIELDS, VectorField

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
JOINT_TYPE = "sensor_msgs/msg/JointState"
TF_TYPE = "tf2_msgs/msg/TFMessage"
TF_TOPICS = ("/tf", "/tf_static")
EVENT_TYPE = "std_msgs/msg/String"
STATE_SOURCES = ("pose", "tf", "joints")
ACTION_SOURCES = ("pose", "joints", "next_state")


@dataclass(frozen=True)
class CameraSpec:
    topic: str
    type: str = "sensor_msgs/msg/Image"


@dataclass(frozen=True)
class StreamSpec:
    """A state or action stream; which fields apply depends on ``source``."""

    source: str
    topic: str | None = None
    parent: str | None = None           # tf
    child: str | None = None            # tf
    joints: tuple[str, ...] | None = None
    prismatic: tuple[str, ...] = ()     # joints measured in metres
    frame: str | None = None            # pose: the frame its vectors are in (the state's: for both streams)

    def check(self, role: str, sources: tuple[str, ...]) -> None:
        if self.source not in sources:
            raise InputError(f"{role}.source must be one of {list(sources)}, got {self.source!r}")
        # An action's joints are the state's (checked by the mapping), so it names only its topic.
        needs = {"pose": ("topic",), "tf": ("parent", "child"), "next_state": (),
                 "joints": ("topic", "joints") if role == "state" else ("topic",)}
        for name in needs[self.source]:
            if not getattr(self, name):
                raise InputError(f"{role}.{name} is needed with source {self.source!r}")
        if self.frame is not None and self.source != "pose":
            raise InputError(f"{role}.frame is for a pose source (a tf source is in its parent frame), "
                             f"got source {self.source!r}")
        unknown = sorted(set(self.prismatic) - set(self.joints or ()))
        if unknown:
            raise InputError(f"{role}.prismatic names joints that are not in {role}.joints: {unknown}")

    @property
    def message_type(self) -> str | None:
        return {"pose": POSE_TYPE, "joints": JOINT_TYPE, "tf": TF_TYPE}.get(self.source)

    def describe(self) -> str:
        """How episodes record where the vectors came from."""
        return f"tf:{self.parent}->{self.child}" if self.source == "tf" else self.topic or self.source

    def fields(self) -> tuple[VectorField, ...]:
        if self.source == "joints":
            return tuple(VectorField(name, "m" if name in self.prismatic else "rad") for name in self.joints)
        return POSE_FIELDS


@dataclass(frozen=True)
class RobotMapping:
    camera: CameraSpec
    state: StreamSpec
    action: StreamSpec
    events: str | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if self.camera.type not in IMAGE_TYPES:
            raise InputError(f"camera.type must be one of {list(IMAGE_TYPES)}, got {self.camera.type!r}")
        self.state.check("state", STATE_SOURCES)
        self.action.check("action", ACTION_SOURCES)
        if self.action.source == "joints" and self.state.source != "joints":
            raise InputError("action.source joints needs state.source joints (the same joints, commanded)")
        if self.action.frame is not None and self.action.frame != self.reference_frame:
            raise InputError(f"action.frame {self.action.frame!r} must be the state's frame "
                             f"{self.reference_frame!r}: both are vectors in one frame (action poses in another "
                             f"are transformed into it)")
        if self.action.source == "joints" and self.action.joints not in (None, self.state.joints):
            raise InputError(f"action.joints must be the state's joints {list(self.state.joints)}, "
                             f"got {list(self.action.joints)}")

    @property
    def reference_frame(self) -> str | None:
        """The frame state and action vectors are in, where the mapping says; None: the state messages'."""
        return self.state.parent if self.state.source == "tf" else self.state.frame

    @property
    def state_fields(self) -> tuple[VectorField, ...]:
        return self.state.fields()

    @property
    def action_fields(self) -> tuple[VectorField, ...]:
        """The action's layout: the state's, since an action is a commanded (or the next) state."""
        return self.state.fields()

    def check_vectors(self, state_names: tuple[str, ...], action_names: tuple[str, ...], state_dim: int,
                      action_dim: int, what: str) -> None:
        """InputError unless ``what`` (a model) was trained on this mapping's vector layout."""
        ours = tuple(f.name for f in self.state_fields), tuple(f.name for f in self.action_fields)
        if (len(ours[0]), len(ours[1])) != (state_dim, action_dim) or \
                (state_names and state_names != ours[0]) or (action_names and action_names != ours[1]):
            raise InputError(f"{what} takes states {list(state_names) or state_dim} and actions "
                             f"{list(action_names) or action_dim}, but robot mapping {self.name!r} gives states "
                             f"{list(ours[0])} and actions {list(ours[1])}")

    def renamed(self, topics: dict[str, str]) -> "RobotMapping":
        """The same mapping with its camera, state and action topics renamed (a node's remaps applied), so
        that everything it says names the topics as subscribed."""
        def rename(spec):
            return replace(spec, topic=topics.get(spec.topic, spec.topic)) if spec.topic else spec
        return replace(self, camera=rename(self.camera), state=rename(self.state), action=rename(self.action))

    @classmethod
    def load(cls, name_or_path: str | Path) -> "RobotMapping":
        """A shipped mapping by name (``sim``, ``tf_arm``, ...) or a YAML file."""
        path = assets.config_file("robots", name_or_path)
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as error:
            raise InputError(f"robot mapping {path} is not valid YAML: {error}") from error
        if not isinstance(data, dict):
            raise InputError(f"robot mapping {path} must be a mapping, got {type(data).__name__}")
        data.setdefault("name", path.stem)
        return typed_json.load(cls, data, f"robot mapping {path}")
