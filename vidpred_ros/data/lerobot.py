"""LeRobot datasets in and out: `vidpred import-lerobot` and `vidpred export-lerobot` (docs/data.md).

A LeRobotDataset (format v3.0, the ``lerobot`` package's) is a folder:

```
meta/info.json                              fps, features (dtype, shape, names), path templates
meta/tasks.parquet                          task strings (the index) and their task_index
meta/episodes/chunk-000/file-000.parquet    per episode: length, rows, tasks, each video's file and time span
data/chunk-000/file-000.parquet             per frame: features, timestamp, frame/episode/task index
videos/<camera>/chunk-000/file-000.mp4      a camera's frames, episodes one after another
```

Both directions read and write these files directly (pyarrow, PyAV), without
``lerobot`` at run time; the tests check them against lerobot's own writer and
loader. Import resamples each episode to the training rate as the bag converter
does (the frame nearest each grid time, within half a frame), and preprocesses
images with the same crop and resize. Export writes what lerobot's recorder
writes: the camera as AV1 video (or lossless PNG images), states and actions
under their field names, one task per episode.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.format import MANIFEST, Episode, EpisodeInfo, SourceReport
from vidpred_ros.errors import InputError
from vidpred_ros.fileio import raise_write_failure
from vidpred_ros.options import check, option
from vidpred_ros.robot.messages import decode_rgb
from vidpred_ros.robot.preprocess import crop_and_resize
from vidpred_ros.robot.sync import nearest
from vidpred_ros.robot.vectors import VectorField

CODEBASE_VERSION = "v3.0"
INFO = Path("meta") / "info.json"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
UNITS = {"rad": ("rad", 1.0), "deg": ("rad", math.pi / 180.0), "m": ("m", 1.0)}
#: Columns every LeRobot frame has besides its features.
INDEX_FEATURES = {name: {"dtype": dtype, "shape": [1], "names": None} for name, dtype in (
    ("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"), ("index", "int64"),
    ("task_index", "int64"))}


def _needs(module: str):
    """pyarrow and PyAV are the ``lerobot`` extra's: imported when a LeRobot dataset is read or written."""
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError:
        raise InputError(f"LeRobot datasets need {module}: pip install 'vidpred_ros[lerobot]'") from None


@dataclass(frozen=True)
class LeRobotMapping:
    """Which features of a LeRobot dataset are the camera, the state and the action, and what they measure."""

    camera: str = option("", "the camera feature (e.g. observation.images.front); empty: the dataset's only one")
    state: str = option("observation.state", "the state feature")
    action: str = option("action", "the action feature (absolute targets, as the robot was commanded)")
    state_names: tuple[str, ...] = option((), "the state's entries to keep, in this order (names from "
                                              "meta/info.json); empty: all")
    action_names: tuple[str, ...] = option((), "the action's entries to keep; empty: the state's names where "
                                               "the action has them, else all")
    unit: str = option("rad", "what the state and action entries measure: rad, deg (converted to rad) or m",
                       choices=tuple(UNITS))

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class _Layout:
    """A dataset's features as the import uses them."""

    root: Path
    fps: float
    camera: str
    camera_dtype: str               # "video" or "image"
    state_columns: np.ndarray       # indices into the state feature
    action_columns: np.ndarray
    state_fields: tuple[VectorField, ...]
    action_fields: tuple[VectorField, ...]
    scale: float
    video_path: str | None


def _read_info(root: Path) -> dict[str, Any]:
    path = root / INFO
    if not path.is_file():
        raise InputError(f"LeRobot dataset {root}: {INFO} is missing (not a LeRobotDataset folder)")
    try:
        info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise InputError(f"{path} is not valid JSON: {error}") from None
    version = info.get("codebase_version") if isinstance(info, dict) else None
    if not isinstance(version, str) or not version.startswith("v3."):
        raise InputError(f"{path}: codebase_version {version!r} is not {CODEBASE_VERSION}; convert older datasets "
                         f"with lerobot's convert_dataset_v21_to_v30")
    for key in ("fps", "features"):
        if key not in info:
            raise InputError(f"{path}: field {key!r} is missing")
    return info


def _feature(info: dict, path: Path, key: str, role: str, dtypes: tuple[str, ...]) -> dict[str, Any]:
    features = info["features"]
    if key not in features:
        raise InputError(f"{path}: no {role} feature {key!r}; the dataset has {sorted(features)}")
    feature = features[key]
    if feature.get("dtype") not in dtypes:
        raise InputError(f"{path}: {role} feature {key!r} has dtype {feature.get('dtype')!r}, expected "
                         f"{' or '.join(dtypes)}")
    return feature


def _columns(feature: dict, key: str, wanted: tuple[str, ...], path: Path) -> tuple[np.ndarray, tuple[str, ...]]:
    shape = feature.get("shape") or [0]
    names = feature.get("names")
    if isinstance(names, dict):  # older datasets: {"motors": [...]}
        names = next(iter(names.values()), None)
    names = tuple(names) if isinstance(names, (list, tuple)) and len(names) == shape[0] else \
        tuple(f"{key}_{i}" for i in range(shape[0]))
    if not wanted:
        return np.arange(len(names)), names
    missing = [n for n in wanted if n not in names]
    if missing:
        raise InputError(f"{path}: feature {key!r} has no entries {missing}; it has {list(names)}")
    return np.array([names.index(n) for n in wanted]), tuple(wanted)


def _layout(root: Path, mapping: LeRobotMapping) -> _Layout:
    info = _read_info(root)
    path = root / INFO
    cameras = [k for k, f in info["features"].items() if f.get("dtype") in ("video", "image")]
    camera = mapping.camera
    if not camera:
        if len(cameras) != 1:
            raise InputError(f"{path}: choose the camera with --camera, one of {cameras}" if cameras else
                             f"{path}: the dataset has no camera (no video or image feature)")
        camera = cameras[0]
    camera_feature = _feature(info, path, camera, "camera", ("video", "image"))
    state = _feature(info, path, mapping.state, "state", ("float32", "float64"))
    action = _feature(info, path, mapping.action, "action", ("float32", "float64"))
    state_columns, state_names = _columns(state, mapping.state, mapping.state_names, path)
    action_wanted = mapping.action_names
    if not action_wanted:
        _, every = _columns(action, mapping.action, (), path)
        action_wanted = state_names if set(state_names) <= set(every) and mapping.state_names else ()
    action_columns, action_names = _columns(action, mapping.action, action_wanted, path)
    unit, scale = UNITS[mapping.unit]
    return _Layout(root, float(info["fps"]), camera, camera_feature["dtype"], state_columns, action_columns,
                   tuple(VectorField(n, unit) for n in state_names), tuple(VectorField(n, unit) for n in action_names),
                   scale, info.get("video_path") or VIDEO_PATH)


def _parquet_files(root: Path, folder: str) -> list[Path]:
    files = sorted((root / folder).glob("*/*.parquet"))
    if not files:
        raise InputError(f"LeRobot dataset {root}: no parquet files under {folder}/")
    return files


def _read_table(path: Path, columns: list[str] | None = None):
    pq = _needs("pyarrow.parquet")
    try:
        return pq.read_table(path, columns=columns)
    except (OSError, ValueError) as error:  # pyarrow's ArrowInvalid is a ValueError
        raise InputError(f"{path}: cannot be read as parquet ({error})") from None


def _tasks(root: Path) -> dict[int, str]:
    path = root / "meta" / "tasks.parquet"
    if not path.is_file():
        return {}
    table = _read_table(path).to_pydict()
    names = table.get("task") or table.get("__index_level_0__") or []
    return {int(i): str(t) for i, t in zip(table.get("task_index", []), names, strict=False)}


def _video_frames(path: Path, start_s: float, end_s: float, image_size: int) -> tuple[np.ndarray, np.ndarray]:
    """(times, model-size frames) of the video's frames in [start_s, end_s], decoded with PyAV."""
    av = _needs("av")
    if not path.is_file():
        raise InputError(f"video {path} is missing")
    times, frames = [], []
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            for frame in container.decode(stream):
                t = float(frame.pts * stream.time_base)
                if t > end_s + 1e-3:
                    break
                if t >= start_s - 1e-3:
                    times.append(t - start_s)
                    frames.append(crop_and_resize(frame.to_ndarray(format="rgb24"), image_size))
    except av.error.FFmpegError as error:
        raise InputError(f"video {path} cannot be decoded: {error}") from None
    if not frames:
        raise InputError(f"video {path} has no frame between {start_s:.3f} and {end_s:.3f} s")
    order = np.argsort(times, kind="stable")  # presentation order, whatever order the decoder gave
    return np.array(times)[order], np.stack(frames)[order]


def _resample(timestamps: np.ndarray, fps: float, rate_hz: float) -> np.ndarray:
    """Indices of the frames nearest each grid time at ``rate_hz`` from the first frame, within half a frame."""
    if rate_hz > fps + 1e-9:
        raise InputError(f"a dataset at {fps:g} fps cannot give {rate_hz:g} Hz frames; choose --rate {fps:g} or less")
    grid = timestamps[0] + np.arange(0.0, timestamps[-1] - timestamps[0] + 0.5 / fps, 1.0 / rate_hz)
    index, distance = nearest(timestamps, grid)
    return index[distance <= 0.5 / fps + 1e-6]


def read_lerobot(root: Path, mapping: LeRobotMapping, image_size: int, rate_hz: float,
                 min_frames: int) -> tuple[list[Episode], SourceReport, tuple[tuple[VectorField, ...], ...]]:
    """The episodes of a LeRobot dataset folder at the training rate; its report; its state and action fields."""
    root = Path(root)
    layout = _layout(root, mapping)
    tasks = _tasks(root)
    episodes_meta = []
    for path in _parquet_files(root, "meta/episodes"):
        episodes_meta += _read_table(path).to_pylist()
    columns = [mapping.state, mapping.action, "timestamp", "episode_index", "task_index"]
    columns += [layout.camera] if layout.camera_dtype == "image" else []
    frames_by_episode: dict[int, dict[str, list]] = {}
    for path in _parquet_files(root, "data"):
        try:
            table = _read_table(path, columns=columns).to_pydict()
        except InputError as error:
            raise InputError(f"{error}; the dataset's frames need columns {columns}") from None
        for row, episode in enumerate(table["episode_index"]):
            rows = frames_by_episode.setdefault(int(episode), {key: [] for key in columns})
            for key in columns:
                rows[key].append(table[key][row])
    episodes, total, kept = [], 0, 0
    for meta in sorted(episodes_meta, key=lambda m: m["episode_index"]):
        index = int(meta["episode_index"])
        rows = frames_by_episode.get(index)
        if not rows:
            raise InputError(f"LeRobot dataset {root}: episode {index} has no frames under data/")
        timestamps = np.asarray(rows["timestamp"], np.float64)
        order = np.argsort(timestamps, kind="stable")
        timestamps = timestamps[order]
        total += len(timestamps)
        chosen = order[_resample(timestamps, layout.fps, rate_hz)]
        if len(chosen) < min_frames:
            continue
        states = np.asarray(rows[mapping.state], np.float64)[:, layout.state_columns] * layout.scale
        actions = np.asarray(rows[mapping.action], np.float64)[:, layout.action_columns] * layout.scale
        if layout.camera_dtype == "image":
            images = np.stack([crop_and_resize(decode_rgb(_image_bytes(rows[layout.camera][i], root),
                                                          f"{root} episode {index} frame {i} image"), image_size)
                               for i in chosen])
        else:
            images = _episode_video(layout, meta, np.asarray(rows["timestamp"], np.float64)[chosen], image_size)
        task_index = int(rows["task_index"][chosen[0]])
        episodes.append(Episode(images, states[chosen].astype(np.float32), actions[chosen].astype(np.float32),
                                EpisodeInfo(source_file=str(root), example=index, format="lerobot",
                                            task=tasks.get(task_index))))
        kept += len(chosen)
    report = SourceReport(str(root), len(episodes), kept, total)
    return episodes, report, (layout.state_fields, layout.action_fields)


def _image_bytes(cell: Any, root: Path) -> bytes:
    """An image cell of the frames' table: {"bytes": ..., "path": ...}, the bytes inline or in a file."""
    if isinstance(cell, dict) and cell.get("bytes"):
        return cell["bytes"]
    if isinstance(cell, dict) and cell.get("path"):
        path = Path(cell["path"]) if Path(cell["path"]).is_absolute() else root / cell["path"]
        if not path.is_file():
            raise InputError(f"image {path} is missing")
        return path.read_bytes()
    raise InputError(f"LeRobot dataset {root}: an image cell holds neither bytes nor a path")


def _episode_video(layout: _Layout, meta: dict, timestamps: np.ndarray, image_size: int) -> np.ndarray:
    key = f"videos/{layout.camera}"
    try:
        path = layout.root / layout.video_path.format(video_key=layout.camera,
                                                      chunk_index=int(meta[f"{key}/chunk_index"]),
                                                      file_index=int(meta[f"{key}/file_index"]))
        start, end = float(meta[f"{key}/from_timestamp"]), float(meta[f"{key}/to_timestamp"])
    except KeyError as error:
        raise InputError(f"LeRobot dataset {layout.root}: episode {meta.get('episode_index')} has no {error.args[0]} "
                         f"in meta/episodes") from None
    times, frames = _video_frames(path, start, end, image_size)
    index, distance = nearest(times, timestamps)
    if distance.max() > 0.5 / layout.fps + 1e-3:
        raise InputError(f"video {path}: no frame within half a frame of timestamp "
                         f"{timestamps[int(np.argmax(distance))]:.3f} s")
    return frames[index]


def dataset_folder(name: str) -> Path:
    """A dataset folder as given, or a Hub repo id (``user/name``) downloaded with huggingface_hub."""
    path = Path(name)
    if path.exists() or name.count("/") != 1 or name.startswith((".", "/")):
        return path
    try:
        from huggingface_hub import snapshot_download
    except ImportError:
        raise InputError(f"{name} is not a folder; to download it from the Hugging Face Hub, pip install "
                         f"huggingface_hub") from None
    try:
        return Path(snapshot_download(name, repo_type="dataset"))
    except Exception as error:  # the Hub's errors are many (offline, not found, gated): each names the cause
        raise InputError(f"{name} is not a folder, and the Hub did not give it: {type(error).__name__}: "
                         f"{error}") from None


# -- export ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExportOptions:
    storage: str = option("video", "the camera as video (AV1, as lerobot records it; lossy) or as PNG images "
                                   "(lossless, larger)", choices=("video", "image"))
    camera: str = option("observation.images.main", "the camera's feature name")
    task: str = option("push the objects in the bin", "the task of episodes that do not name one")
    repo_id: str = option("local/vidpred", "the dataset's repo id in meta/info.json")
    robot_type: str = option("", "robot_type in meta/info.json (empty: none)")
    vcodec: str = option("libsvtav1", "video codec (libsvtav1 as lerobot's default, or libx264)",
                         choices=("libsvtav1", "libx264"))
    crf: int = option(30, "video quality: lower is better and larger (lerobot's default 30)", low=0, high=63)

    def __post_init__(self) -> None:
        check(self)


@contextmanager
def _scheduling_kept() -> Iterator[None]:
    """SVT-AV1 makes the thread that runs an encoder real-time (SCHED_FIFO) where it is allowed to, as root
    is; every process started from that thread afterwards would inherit it, and a busy one would starve the
    machine's other work. The thread's policy is put back."""
    if not hasattr(os, "sched_getscheduler"):  # not Linux
        yield
        return
    policy, priority = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        yield
    finally:
        if os.sched_getscheduler(0) != policy:
            os.sched_setscheduler(0, policy, priority)


def _encode_video(path: Path, frames: np.ndarray, fps: int, options: ExportOptions) -> None:
    """All frames into one MP4 at ``fps`` (yuv420p, a keyframe every 2 frames, as lerobot encodes), frame i at
    i / fps exactly."""
    av = _needs("av")
    from fractions import Fraction
    path.parent.mkdir(parents=True, exist_ok=True)
    with _scheduling_kept(), av.open(str(path), "w") as container:
        stream = container.add_stream(options.vcodec, rate=fps)
        stream.width, stream.height = int(frames.shape[2]), int(frames.shape[1])
        stream.pix_fmt = "yuv420p"
        stream.time_base = Fraction(1, fps)
        stream.options = {"crf": str(options.crf), "g": "2"}
        for i, image in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = i
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _stats(values: np.ndarray) -> dict[str, list]:
    return {"min": values.min(0).tolist(), "max": values.max(0).tolist(), "mean": values.mean(0).tolist(),
            "std": values.std(0).tolist(), "count": [int(len(values))]}


def write_lerobot(out: Path, episodes: list[Episode], fps: float, state_fields: tuple[VectorField, ...],
                  action_fields: tuple[VectorField, ...], options: ExportOptions = ExportOptions()) -> dict[str, Any]:
    """A LeRobotDataset v3.0 folder at ``out`` from episodes, written in a staging folder and renamed."""
    pa = _needs("pyarrow")
    pq = _needs("pyarrow.parquet")
    out = Path(out)
    if out.exists():
        raise InputError(f"output dataset {out} already exists; choose a new path or remove it")
    if not episodes:
        raise InputError("no episodes to export")
    if abs(fps - round(fps)) > 1e-6:
        raise InputError(f"LeRobot datasets have a whole number of frames per second, the shards have {fps:g} Hz")
    fps = int(round(fps))
    staging = out.with_name(f".{out.name}.partial")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        staging.mkdir(parents=True)
        _write_folder(staging, episodes, fps, state_fields, action_fields, options, pa, pq)
        staging.rename(out)
    except OSError as error:
        shutil.rmtree(staging, ignore_errors=True)
        raise_write_failure(out, error)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return {"dataset": str(out), "episodes": len(episodes), "frames": int(sum(len(e.images) for e in episodes)),
            "fps": fps, "storage": options.storage}


def _write_folder(root: Path, episodes: list[Episode], fps: int, state_fields, action_fields,
                  options: ExportOptions, pa, pq) -> None:
    camera = options.camera
    size = int(episodes[0].images.shape[1])
    task_names = list(dict.fromkeys(e.info.task or options.task for e in episodes))
    lengths = [len(e.images) for e in episodes]
    starts = np.concatenate([[0], np.cumsum(lengths)])
    frames = np.concatenate([e.images for e in episodes])
    states = np.concatenate([e.states for e in episodes]).astype(np.float32)
    actions = np.concatenate([e.actions for e in episodes]).astype(np.float32)
    frame_index = np.concatenate([np.arange(n) for n in lengths])
    episode_index = np.concatenate([np.full(n, i) for i, n in enumerate(lengths)])
    task_index = np.concatenate([np.full(n, task_names.index(e.info.task or options.task))
                                 for e, n in zip(episodes, lengths, strict=True)])
    timestamps = (frame_index / fps).astype(np.float32)

    columns = {}
    if options.storage == "image":
        import cv2
        columns[camera] = pa.array([{"bytes": cv2.imencode(".png", image[:, :, ::-1])[1].tobytes(), "path": None}
                                    for image in frames],
                                   type=pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
    columns["observation.state"] = pa.FixedSizeListArray.from_arrays(pa.array(states.ravel()), states.shape[1])
    columns["action"] = pa.FixedSizeListArray.from_arrays(pa.array(actions.ravel()), actions.shape[1])
    columns.update({"timestamp": pa.array(timestamps), "frame_index": pa.array(frame_index.astype(np.int64)),
                    "episode_index": pa.array(episode_index.astype(np.int64)),
                    "index": pa.array(np.arange(len(frames), dtype=np.int64)),
                    "task_index": pa.array(task_index.astype(np.int64))})
    data = root / DATA_PATH.format(chunk_index=0, file_index=0)
    data.parent.mkdir(parents=True)
    pq.write_table(pa.table(columns), data)

    video = root / VIDEO_PATH.format(video_key=camera, chunk_index=0, file_index=0)
    if options.storage == "video":
        _encode_video(video, frames, fps, options)
    episode_rows = []
    for i, episode in enumerate(episodes):
        row = {"episode_index": i, "tasks": [episode.info.task or options.task], "length": lengths[i],
               "data/chunk_index": 0, "data/file_index": 0, "dataset_from_index": int(starts[i]),
               "dataset_to_index": int(starts[i + 1])}
        if options.storage == "video":
            row.update({f"videos/{camera}/chunk_index": 0, f"videos/{camera}/file_index": 0,
                        f"videos/{camera}/from_timestamp": float(starts[i] / fps),
                        f"videos/{camera}/to_timestamp": float(starts[i + 1] / fps)})
        row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        episode_rows.append(row)
    meta_episodes = root / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    meta_episodes.parent.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(episode_rows), meta_episodes)
    # The task strings are the index of a pandas frame (lerobot reads them with pandas.read_parquet).
    tasks = pa.table({"task_index": pa.array(range(len(task_names)), pa.int64()), "__index_level_0__": task_names})
    pandas_meta = {"index_columns": ["__index_level_0__"], "column_indexes": [], "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
         "metadata": None},
        {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object",
         "metadata": None}], "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.0.0"}
    pq.write_table(tasks.replace_schema_metadata({"pandas": json.dumps(pandas_meta)}), root / "meta" / "tasks.parquet")

    camera_info = {"video.height": size, "video.width": size, "video.codec": "av1" if options.vcodec == "libsvtav1"
                   else "h264", "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": fps,
                   "video.channels": 3, "has_audio": False}
    features = {
        camera: {"dtype": options.storage, "shape": [size, size, 3], "names": ["height", "width", "channels"],
                 **({"info": camera_info} if options.storage == "video" else {})},
        "observation.state": {"dtype": "float32", "shape": [len(state_fields)],
                              "names": [f.name for f in state_fields]},
        "action": {"dtype": "float32", "shape": [len(action_fields)], "names": [f.name for f in action_fields]},
        **INDEX_FEATURES}
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": options.robot_type or None,
            "total_episodes": len(episodes), "total_frames": int(len(frames)), "total_tasks": len(task_names),
            "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200, "fps": fps,
            "splits": {"train": f"0:{len(episodes)}"}, "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if options.storage == "video" else None, "features": features}
    (root / INFO).write_text(json.dumps(info, indent=4))
    images = frames.reshape(-1, 3).astype(np.float64) / 255.0
    image_stats = {k: [[[v]] for v in values] if k != "count" else values for k, values in _stats(images).items()}
    stats = {camera: image_stats, "observation.state": _stats(states), "action": _stats(actions),
             "timestamp": _stats(timestamps[:, None]), "frame_index": _stats(frame_index[:, None]),
             "episode_index": _stats(episode_index[:, None]), "index": _stats(np.arange(len(frames))[:, None]),
             "task_index": _stats(task_index[:, None])}
    (root / "meta" / "stats.json").write_text(json.dumps(stats, indent=4))


def export_lerobot(source: Path, out: Path, options: ExportOptions = ExportOptions(),
                   conversion: ConversionOptions = ConversionOptions()) -> dict[str, Any]:
    """A shard folder, or a bag (converted with ``conversion`` first), as a LeRobot dataset at ``out``."""
    from vidpred_ros.data.convert import convert_all
    from vidpred_ros.data.shards import load_manifest, read_episode

    source, out = Path(source), Path(out)
    if out.exists():
        raise InputError(f"output dataset {out} already exists; choose a new path or remove it")
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="vidpred-export-") as scratch:
        shards = source
        if not (source / MANIFEST).is_file():
            if not source.exists():
                raise InputError(f"{source} does not exist")
            shards = Path(scratch) / "shards"
            convert_all([source], shards, conversion, progress=False)
        manifest = load_manifest(shards)
        episodes = [read_episode(shards, entry) for entry in manifest.episodes]
        meta = manifest.meta
        report = write_lerobot(out, episodes, meta.frame_rate_hz, meta.state_fields, meta.action_fields, options)
    seconds = time.perf_counter() - start
    return {**report, "seconds": seconds, "frames_per_s": report["frames"] / seconds}
