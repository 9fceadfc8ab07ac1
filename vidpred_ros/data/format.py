"""The shard format's typed contracts: one owner for every field of the files and reports.

```
DIR/manifest.json            ShardManifest, written last: every file's sha256, shape, dtype; episodes; statistics
DIR/<shard>/shard.json       ShardRecord: the shard's source, metadata, episodes and file hashes
DIR/<shard>/frames.npy       (N, S, S, 3) uint8, preprocessed images of all episodes, concatenated
DIR/<shard>/states.npy       (N, state_dim) float32
DIR/<shard>/actions.npy      (N, action_dim) float32, action t moves frame t to frame t+1
DIR/<shard>/episodes.npy     (N,) int32, the episode (within the shard) of each frame
```

A field added to the format is added here, once; readers and writers go
through these classes, and ``vidpred_ros.typed_json`` checks them field by field on reading.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from vidpred_ros.robot.vectors import VectorField, VectorLayout

FORMAT = "vidpred-shards"
VERSION = 2   # 2: the vector layouts (state_fields, action_fields)
MANIFEST = "manifest.json"
SHARD_RECORD = "shard.json"
#: Present while a conversion into the folder runs, and left by one that stopped: the folder is refused
#: (verify, loaders) until the same conversion, run again, resumes and finishes.
INCOMPLETE = "conversion.incomplete"
ARRAYS = ("frames", "states", "actions", "episodes")


@dataclass(frozen=True)
class EpisodeInfo:
    """Where an episode came from; bags fill the first group, TFRecord files and LeRobot datasets the second."""

    source_bag: str | None = None
    segment: str | None = None
    topics: dict[str, str] | None = None
    time_range_ns: tuple[int, int] | None = None
    sync_error_ms: dict[str, dict[str, float]] | None = None
    push: dict[str, Any] | None = None          # the push event's fields (motion, objects, ...)
    source_file: str | None = None
    example: int | None = None
    format: str | None = None
    split: str | None = None
    objects: str | None = None
    task: str | None = None                     # a LeRobot episode's task

    @property
    def object_set(self) -> str | None:
        """"seen" or "novel" where the source says so (a TFRecord split, or a bag's push event)."""
        return self.objects or (self.push or {}).get("objects")


@dataclass(frozen=True, kw_only=True)
class EpisodeEntry(EpisodeInfo):
    """One row of the episode table: rows [start, start + length) of its shard's arrays, and its origin."""

    start: int
    length: int
    shard: str | None = None     # in the manifest only
    id: str | None = None        # "<shard>/<index>", in the manifest only

    @classmethod
    def of(cls, info: EpisodeInfo, **row: Any) -> "EpisodeEntry":
        return cls(**{f.name: getattr(info, f.name) for f in fields(EpisodeInfo)}, **row)

    @property
    def info(self) -> EpisodeInfo:
        return EpisodeInfo(**{f.name: getattr(self, f.name) for f in fields(EpisodeInfo)})


@dataclass(frozen=True)
class Episode:
    """One synchronised push: images (T, S, S, 3) uint8, states (T, D) and actions (T, A) float32."""

    images: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    info: EpisodeInfo = field(default_factory=EpisodeInfo)


@dataclass(frozen=True)
class FileEntry:
    sha256: str
    shape: tuple[int, ...]
    dtype: str


@dataclass(frozen=True)
class SourceId:
    """What identifies a source for resuming: its path as given, its size and an XXH3-64 digest of its bytes
    (a change anywhere, even one that keeps the size, converts the source again).

    Shards written before the XXH3 digest carry a CRC-32 instead: they still load, and since their
    identity never equals a new one, resuming converts their sources once more."""

    path: str
    bytes: int
    xxh3_64: str | None = None
    crc32: int | None = None


@dataclass(frozen=True)
class ShardMeta(VectorLayout):
    """What every shard of a folder must agree on."""

    image_size: int
    frame_rate_hz: float
    state_fields: tuple[VectorField, ...]
    action_fields: tuple[VectorField, ...]


@dataclass(frozen=True)
class ShardRecord:
    name: str
    source: SourceId
    meta: ShardMeta
    conversion: dict[str, Any]
    episodes: tuple[EpisodeEntry, ...]
    files: dict[str, FileEntry] = field(default_factory=dict)


@dataclass(frozen=True)
class ShardEntry:
    source: SourceId
    files: dict[str, FileEntry]   # path relative to the shard folder's parent -> entry


@dataclass(frozen=True)
class Stats:
    state_mean: tuple[float, ...]
    state_std: tuple[float, ...]
    action_mean: tuple[float, ...]
    action_std: tuple[float, ...]


@dataclass(frozen=True)
class ShardManifest:
    format: str
    version: int
    meta: ShardMeta
    frames: int
    shards: dict[str, ShardEntry]
    episodes: tuple[EpisodeEntry, ...]
    stats: Stats


@dataclass(frozen=True)
class SourceReport:
    """What converting one source gave."""

    bag: str
    episodes: int
    frames: int
    images_in_bag: int
    dropped_grid_points: int = 0   # the sum of lost_frames
    segment: str | None = None     # the segmentation used (bags)
    #: By topic and reason: not finite, not a unit quaternion, no pixels, a size that disagrees with the image's
    #: fields, another size or encoding than the camera's, an isolated jump of a value or stamp (what a flipped
    #: bit makes of a recorded number).
    dropped_messages: dict[str, dict[str, int]] | None = None
    #: Grid points (frames at the training rate) of the pushes that reached no shard, by reason.
    lost_frames: dict[str, int] | None = None
    #: Recorded seconds that reached no shard, by reason ("outside the pushes", and the lost frames' time).
    lost_seconds: dict[str, float] | None = None
    recorded_seconds: float | None = None   # the camera's first to last stamp, plus one grid step
    kept_seconds: float | None = None
    seconds: float = 0.0
    #: Whether the bag's storage checks its own bytes: mcap carries CRCs; sqlite3 does not, so a flipped bit
    #: in a stored number is caught only where it makes a value, stamp or size implausible (above).
    checksums: bool | None = None


@dataclass(frozen=True)
class ConversionReport:
    """What ``vidpred bag2shards`` / ``import-tfrecord`` print."""

    out: str
    converted: tuple[str, ...]
    skipped: tuple[str, ...]
    failed: dict[str, str]
    frames: int
    seconds: float
    input_images: int
    input_images_per_s: float
    frames_per_s: float
    episodes_total: int
    reports: tuple[SourceReport, ...]
