"""State and action vectors: their layouts, units, and the 5-D pose layout of the paper.

state  = measured gripper pose   -> [x, y, z, pitch, yaw]   (the paper's "vec_pitch_yaw")
action = commanded gripper pose  -> [x, y, z, pitch, yaw]

Position in metres in the robot's base frame. ``pitch`` is the angle of the
tool's pointing axis (its z axis) below the horizontal, so a tool pointing
straight down has pitch = pi/2; ``yaw`` is the heading of the tool's x axis
about the vertical, in (-pi, pi]. Both stay away from their wrap-around for a
tool held downwards with its x axis roughly along +x, as the simulator does.
This module is the one owner of that layout, of the units of every vector
field, and of the normalisation floor per unit. A joint-space robot's vectors
are its joint positions (``vidpred_ros.robot.mapping``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vidpred_ros.errors import InputError
from vidpred_ros.robot.messages import pose_to_arrays


@dataclass(frozen=True)
class VectorField:
    name: str
    unit: str    # "m" or "rad"


class VectorLayout:
    """The dimensions of a dataclass that declares ``state_fields`` and ``action_fields``."""

    state_fields: tuple[VectorField, ...]
    action_fields: tuple[VectorField, ...]

    @property
    def state_dim(self) -> int:
        return len(self.state_fields)

    @property
    def action_dim(self) -> int:
        return len(self.action_fields)


POSE_FIELDS = (VectorField("x", "m"), VectorField("y", "m"), VectorField("z", "m"), VectorField("pitch", "rad"),
               VectorField("yaw", "rad"))
VECTOR_DIM = len(POSE_FIELDS)

#: The smallest standard deviation a dimension is normalised by, per unit. A dimension that barely
#: moves in the training data (the pitch of a tool held down: std ~3e-4 rad) would otherwise turn a
#: small offset between measured and commanded values (0.03 rad) into dozens of standard deviations
#: at the model's input. A centimetre and about a degree are below what a push changes.
NORMALISATION_FLOOR = {"m": 0.01, "rad": 0.02}


def normalisation_scale(std: tuple[float, ...], fields: tuple[VectorField, ...]) -> tuple[float, ...]:
    """The std a model divides each dimension by: the data's, but never below its unit's floor."""
    if len(std) != len(fields):
        raise InputError(f"{len(std)} standard deviations for {len(fields)} vector fields")
    unknown = sorted({f.unit for f in fields} - set(NORMALISATION_FLOOR))
    if unknown:
        raise InputError(f"vector field unit(s) {unknown} are not one of {sorted(NORMALISATION_FLOOR)}")
    return tuple(max(float(s), NORMALISATION_FLOOR[f.unit]) for s, f in zip(std, fields, strict=True))


def quaternion_to_matrix(quaternion: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions x, y, z, w (ROS order) to (..., 3, 3) rotation matrices."""
    q = np.asarray(quaternion, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def pose_to_vector(position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
    """(..., 3) positions and (..., 4) quaternions to (..., 5) [x, y, z, pitch, yaw] float32."""
    rotation = quaternion_to_matrix(quaternion)
    axis_z, axis_x = rotation[..., :, 2], rotation[..., :, 0]
    pitch = np.arcsin(np.clip(-axis_z[..., 2], -1.0, 1.0))
    yaw = np.arctan2(axis_x[..., 1], axis_x[..., 0])
    return np.concatenate([np.asarray(position, dtype=np.float64), pitch[..., None], yaw[..., None]],
                          axis=-1).astype(np.float32)


#: How far from 1 a pose's quaternion norm may be: float32 rounding and a driver's own normalisation
#: stay far inside it; a norm farther off is a corrupt value or an unset orientation, not a rotation.
UNIT_QUATERNION_TOLERANCE = 0.01


def unit_quaternions(quaternions: np.ndarray) -> np.ndarray:
    """Which (..., 4) quaternions are finite and of norm 1 within ``UNIT_QUATERNION_TOLERANCE`` (a norm
    that overflows float64 is not)."""
    q = np.asarray(quaternions, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        norm = np.sqrt(np.sum(q * q, axis=-1))
    return np.isfinite(q).all(axis=-1) & (np.abs(norm - 1.0) <= UNIT_QUATERNION_TOLERANCE)


def checked_pose_vectors(positions: np.ndarray, quaternions: np.ndarray, what: str) -> np.ndarray:
    """``pose_to_vector`` of poses that arrive one by one (a request's context, a planner's gripper pose), or
    InputError naming ``what`` (with the index of the pose, for a stack of them) and the bad value."""
    positions = np.asarray(positions, dtype=np.float64)
    quaternions = np.asarray(quaternions, dtype=np.float64)
    flat_positions, flat_quaternions = positions.reshape(-1, 3), quaternions.reshape(-1, 4)
    for index, (position, quaternion) in enumerate(zip(flat_positions, flat_quaternions, strict=True)):
        where = what if positions.ndim == 1 else f"{what}[{index}]"
        if not np.isfinite(position).all():
            raise InputError(f"{where}.position = {position.tolist()}: every value must be finite")
        if not unit_quaternions(quaternion):
            with np.errstate(over="ignore", invalid="ignore"):
                norm = float(np.sqrt(np.sum(quaternion * quaternion)))
            raise InputError(f"{where}.orientation = {quaternion.tolist()} (x, y, z, w) is not a unit quaternion: "
                             f"norm {norm:.6g}, must be 1 within {UNIT_QUATERNION_TOLERANCE:.0%}")
    return pose_to_vector(positions, quaternions)


def pose_message_to_vector(msg, what: str = "pose") -> np.ndarray:
    """A geometry_msgs PoseStamped (rosbags' or rclpy's class) to its 5-D vector; InputError naming ``what``
    for a non-finite position or an orientation that is not a unit quaternion."""
    return checked_pose_vectors(*pose_to_arrays(msg), what)


def next_state_actions(states: np.ndarray) -> np.ndarray:
    """Actions where no command stream exists: the action at step t is the state measured at t + 1.

    A position-controlled arm reaches each commanded pose within a control period,
    so the next measured pose stands in for the command. (K, D) states give
    (K - 1, D) actions. The one owner of this rule, for the converter and the node.
    """
    return np.asarray(states)[1:]


def counterfactual_origin(states: np.ndarray, actions: np.ndarray, context_frames: int) -> np.ndarray:
    """Where counterfactual actions start: the last commanded pose of the context (the action that led
    to its last frame); with a single context frame, its state. (..., T, D) arrays, one origin each.

    Not the last measured state: actions are absolute commanded poses, and a controller's command
    differs from where the tool is (a tool held down: 0.03 rad of pitch, 1-2 cm of lag), so holding
    the measured pose would command a motion.
    """
    if context_frames >= 2:
        return np.asarray(actions)[..., context_frames - 2, :]
    return np.asarray(states)[..., 0, :]


def counterfactual(kind: str, recorded: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """One action set (..., T, A) of absolute commanded poses: "recorded", "zero" (hold ``origin``, the
    last commanded pose) or "scale:F" (F times each recorded step's offset from ``origin``, (..., A))."""
    recorded, origin = np.asarray(recorded), np.asarray(origin)[..., None, :]
    if kind == "recorded":
        return recorded
    if kind == "zero":
        return np.broadcast_to(origin, recorded.shape).copy()
    if kind.startswith("scale:"):
        try:
            factor = float(kind.split(":", 1)[1])
        except ValueError:
            raise InputError(f"action set {kind!r}: the factor must be a number, e.g. scale:1.5") from None
        return origin + factor * (recorded - origin)
    raise InputError(f"unknown action set {kind!r}; use recorded, zero or scale:F")
