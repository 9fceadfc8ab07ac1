"""Importers of the real datasets' TFRecord files, without TensorFlow (docs/data.md).

- ``push``: Google's push dataset (the paper's): one Example per push with
  ``move/{i}/image/encoded`` (JPEG 640x512), ``move/{i}/endeffector/vec_pitch_yaw``
  (state, 5) and ``move/{i}/commanded_pose/vec_pitch_yaw`` (action, 5).
- ``bair``: BAIR robot pushing: ``{i}/image_main/encoded`` (raw 64x64x3 bytes),
  ``{i}/action`` (4) and ``{i}/endeffector_pos`` (state, 3).

The TFRecord framing is read by the ``tfrecord`` package (which also checks
nothing TensorFlow-specific); Examples are parsed with its protobuf classes; JPEGs are
decoded by OpenCV, as bag images are.
Images go through the same preprocessing as bags. The split (``push_train``,
``push_testseen``, ``push_testnovel``) is read from the file name and kept per
episode, with ``objects`` = seen / novel for the paper's two test sets.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vidpred_ros.data.format import Episode, EpisodeInfo
from vidpred_ros.errors import InputError
from vidpred_ros.robot.messages import decode_rgb
from vidpred_ros.robot.preprocess import crop_and_resize
from vidpred_ros.robot.vectors import POSE_FIELDS, VectorField, VectorLayout


@dataclass(frozen=True)
class TFRecordFormat(VectorLayout):
    name: str
    image_key: str
    state_key: str
    action_key: str
    state_fields: tuple[VectorField, ...]
    action_fields: tuple[VectorField, ...]
    raw_image_shape: tuple[int, int, int] | None  # None: encoded (JPEG/PNG)


#: BAIR's end-effector position is in metres; its 4-D action (planar and vertical motion, gripper) is
#: documented only loosely, so its fields are named by index and normalised with the metre floor.
BAIR_POSITION = tuple(VectorField(name, "m") for name in ("x", "y", "z"))
BAIR_ACTION = tuple(VectorField(f"action_{i}", "m") for i in range(4))
FORMATS = {
    "push": TFRecordFormat("push", "move/{i}/image/encoded", "move/{i}/endeffector/vec_pitch_yaw",
                           "move/{i}/commanded_pose/vec_pitch_yaw", POSE_FIELDS, POSE_FIELDS, None),
    "bair": TFRecordFormat("bair", "{i}/image_main/encoded", "{i}/endeffector_pos", "{i}/action", BAIR_POSITION,
                           BAIR_ACTION, (64, 64, 3)),
}


def split_of(path: Path) -> dict[str, str]:
    """The dataset split a file belongs to, from its name (e.g. push_testnovel.tfrecord-00001-of-00010)."""
    name = path.name.lower()
    for split, objects in (("push_testnovel", "novel"), ("push_testseen", "seen"), ("push_train", "seen")):
        if split in name:
            return {"split": split, "objects": objects}
    return {"split": "unknown"}


#: The largest state or action value a record may hold (metres or radians).
MAX_VECTOR_MAGNITUDE = 1e3


def _floats(example: Any, key: str, dim: int, path: Path, index: int) -> np.ndarray:
    values = example.features.feature[key].float_list.value
    if len(values) != dim:
        raise InputError(f"{path}: example {index}: {key!r} has {len(values)} floats, expected {dim}")
    array = np.array(values, dtype=np.float32)
    # Poses in metres and radians, joint angles in radians: anything past the bound is a corrupt record.
    bad = ~np.isfinite(array) | (np.abs(array) > MAX_VECTOR_MAGNITUDE)
    if bad.any():
        at = int(np.flatnonzero(bad)[0])
        raise InputError(f"{path}: example {index}: {key!r}[{at}] = {array[at]}: every value must be finite and "
                         f"within +-{MAX_VECTOR_MAGNITUDE:g}")
    return array


def _image(example: Any, key: str, fmt: TFRecordFormat, path: Path, index: int, size: int) -> np.ndarray:
    data = example.features.feature[key].bytes_list.value
    if len(data) != 1:
        raise InputError(f"{path}: example {index}: {key!r} has {len(data)} byte strings, expected 1")
    if fmt.raw_image_shape is not None:
        expected = int(np.prod(fmt.raw_image_shape))
        if len(data[0]) != expected:
            raise InputError(f"{path}: example {index}: {key!r} has {len(data[0])} bytes, expected {expected}")
        rgb = np.frombuffer(data[0], dtype=np.uint8).reshape(fmt.raw_image_shape)
    else:
        rgb = decode_rgb(data[0], f"{path}: example {index}: {key!r}, an image")
    return crop_and_resize(rgb, size)


def read_tfrecord(path: Path, fmt: TFRecordFormat, image_size: int) -> list[Episode]:
    """Every Example of one file as an episode."""
    # Imported here: the tfrecord package imports PyTorch (a second per process), which bag conversion and its
    # workers do not need.
    from tfrecord import example_pb2
    from tfrecord.reader import tfrecord_iterator

    if not path.is_file():
        raise InputError(f"TFRecord file {path} does not exist")
    episodes = []
    try:
        records = [bytes(view) for view in tfrecord_iterator(str(path))]  # views into a reused buffer
    except Exception as error:  # truncated framing surfaces as struct/IO errors
        raise InputError(f"{path}: not a readable TFRecord file: {type(error).__name__}: {error}") from error
    for index, record in enumerate(records):
        try:
            example = example_pb2.Example.FromString(bytes(record))
        except Exception as error:
            raise InputError(f"{path}: example {index} is not a tf.train.Example: {error}") from error
        features = example.features.feature
        steps = 0
        while fmt.image_key.format(i=steps) in features:
            steps += 1
        if steps == 0:
            raise InputError(f"{path}: example {index} has no {fmt.image_key.format(i=0)!r}; "
                             f"is this the {fmt.name!r} format?")
        images = np.stack([_image(example, fmt.image_key.format(i=i), fmt, path, index, image_size)
                           for i in range(steps)])
        states = np.stack([_floats(example, fmt.state_key.format(i=i), fmt.state_dim, path, index)
                           for i in range(steps)])
        actions = np.stack([_floats(example, fmt.action_key.format(i=i), fmt.action_dim, path, index)
                            for i in range(steps)])
        episodes.append(Episode(images, states, actions,
                                EpisodeInfo(source_file=str(path), example=index, format=fmt.name, **split_of(path))))
    if not episodes:
        raise InputError(f"{path}: holds no example")
    return episodes
