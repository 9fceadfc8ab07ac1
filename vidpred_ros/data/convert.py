"""Sources to training shards: `vidpred bag2shards`, `vidpred import-tfrecord` and `vidpred import-lerobot`.

One shard per source (a bag, a TFRecord file, or a LeRobot dataset folder). A rerun skips sources whose
shard is finished (same path and size); a failed source leaves nothing behind;
with ``keep_going`` the others are still converted and the failures reported.
The manifest is written last.
"""

from __future__ import annotations

import ctypes
import dataclasses
import mmap
import multiprocessing
import multiprocessing.pool
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import xxhash
from tqdm import tqdm

from vidpred_ros import typed_json
from vidpred_ros.data.bags import ConversionOptions, read_episodes
from vidpred_ros.data.format import (
    INCOMPLETE,
    ConversionReport,
    Episode,
    ShardMeta,
    SourceId,
    SourceReport,
)
from vidpred_ros.data.lerobot import LeRobotMapping, read_lerobot
from vidpred_ros.data.shards import (
    shard_name,
    shard_records,
    write_manifest,
    write_shard,
)
from vidpred_ros.data.tfrecord_import import FORMATS, read_tfrecord
from vidpred_ros.errors import InputError
from vidpred_ros.fileio import atomic_write_text, raise_write_failure, remove_staging
from vidpred_ros.options import check, option


def source_id(source: Path) -> SourceId:
    """What identifies a source for resuming: its path as given, its size and an XXH3-64 digest of its files.

    XXH3 rather than a CRC-32 or a cryptographic hash: it runs at ~11 GB/s on one core (CRC-32 at ~1.9 took
    half as long as converting the images), and it guards against accidental change, not an adversary.
    Files are mapped, not read: copying them out of the page cache would take as long again.
    """
    files = [source] if source.is_file() else sorted(p for p in source.rglob("*") if p.is_file())
    sizes = [p.stat().st_size for p in files]
    digest = xxhash.xxh3_64()
    for path, size in zip(files, sizes, strict=True):
        if size:  # an empty file cannot be mapped, and adds nothing
            with open(path, "rb") as handle, mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) as data:
                digest.update(data)
    return SourceId(str(source), sum(sizes), xxh3_64=digest.hexdigest())


def die_with_parent() -> None:
    """Have the kernel end this process when its parent dies, even by SIGKILL (Linux)."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _start_worker() -> None:
    """Pool initializer: one OpenCV thread per worker process (the workers are the parallelism), and the worker
    dies with its parent, the fork server."""
    cv2.setNumThreads(1)
    die_with_parent()


def _worker_pool(workers: int) -> multiprocessing.pool.Pool:
    """Workers forked from a server that imported the converter once: they start in milliseconds, where
    spawned workers each spend about a second importing NumPy, rosbags and OpenCV. The server dies with
    the converting process (``data/forkserver_guard.py``), so a killed conversion leaves no worker behind,
    even one busy reading a bag."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__, "vidpred_ros.data.forkserver_guard"])
    return context.Pool(workers, initializer=_start_worker)


def read_source(kind: str, source: Path, options: ConversionOptions, lerobot: LeRobotMapping = LeRobotMapping()
                ) -> tuple[list[Episode], SourceReport, ShardMeta, dict[str, Any]]:
    """Episodes, report, shard metadata and recorded settings of one source; kind is "bag", "lerobot" (read
    through ``lerobot``) or a TFRecord format."""
    if kind == "bag":
        episodes, report = read_episodes(source, options)
        mapping = options.mapping()
        fields = (mapping.state_fields, mapping.action_fields)
        conversion = {"kind": kind, **options.snapshot()}
    elif kind in FORMATS:
        fmt = FORMATS[kind]
        episodes = read_tfrecord(source, fmt, options.image_size)
        frames = int(sum(len(e.images) for e in episodes))
        report = SourceReport(str(source), len(episodes), frames, frames)
        fields = (fmt.state_fields, fmt.action_fields)
        conversion = {"kind": kind}
    elif kind == "lerobot":
        episodes, report, fields = read_lerobot(source, lerobot, options.image_size, options.rate_hz,
                                                options.min_frames)
        conversion = {"kind": kind, "image_size": options.image_size, "rate_hz": options.rate_hz,
                      "min_frames": options.min_frames, "lerobot": dataclasses.asdict(lerobot)}
    else:
        raise InputError(f"unknown source kind {kind!r}; choose bag or one of {sorted(FORMATS)}")
    return episodes, report, ShardMeta(options.image_size, options.rate_hz, *fields), conversion


def convert_source(kind: str, source: Path, out: Path, options: ConversionOptions,
                   lerobot: LeRobotMapping = LeRobotMapping()) -> SourceReport:
    """Convert one source into its shard; returns its report."""
    start = time.perf_counter()
    episodes, report, meta, conversion = read_source(kind, source, options, lerobot)
    if not episodes:
        how = f"segmentation {report.segment}, " if report.segment else ""
        why = "; ".join(f"{count} {reason}" for reason, count in (report.lost_frames or {}).items())
        raise InputError(f"{kind} {source}: no synchronised push of at least {options.min_frames} frames "
                         f"({how}dropped {report.dropped_grid_points} grid points{': ' + why if why else ''})")
    write_shard(out, shard_name(source), episodes, source_id(source), meta, conversion)
    return dataclasses.replace(report, seconds=time.perf_counter() - start)


def _convert_job(job: tuple[str, Path, Path, ConversionOptions, LeRobotMapping]
                 ) -> tuple[Path, SourceReport | None, str | None]:
    kind, source, out, options, lerobot = job
    try:
        return source, convert_source(kind, source, out, options, lerobot), None
    except InputError as error:
        return source, None, str(error)


@dataclass(frozen=True)
class BatchOptions:
    workers: int = option(1, "sources converted in parallel processes", low=1)
    keep_going: bool = option(False, "convert the other sources when one fails (exit 1)")

    def __post_init__(self) -> None:
        check(self)


def convert_all(sources: list[Path], out: Path, options: ConversionOptions = ConversionOptions(),
                batch: BatchOptions = BatchOptions(), progress: bool = True, kind: str = "bag",
                lerobot: LeRobotMapping = LeRobotMapping()) -> ConversionReport:
    """Convert sources (bags, TFRecord files of format ``kind``, or LeRobot dataset folders with ``kind`` "lerobot"
    and the features ``lerobot`` names) into shards under ``out``."""
    out = Path(out)
    sources = [Path(b) for b in sources]
    workers, keep_going = batch.workers, batch.keep_going
    if not sources:
        raise InputError("no input file or bag given")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise_write_failure(out, error)
    remove_staging(out)  # what a killed run left
    atomic_write_text(out / INCOMPLETE, typed_json.to_text({"sources": [str(s) for s in sources]}) + "\n")
    finished = shard_records(out)
    todo, skipped = [], []
    for bag in sources:
        record = finished.get(shard_name(bag))
        if record is not None and bag.exists() and record.source == source_id(bag):
            skipped.append(str(bag))
        else:
            todo.append(bag)
    start = time.perf_counter()
    reports, failures = [], {}
    jobs = [(kind, bag, out, options, lerobot) for bag in todo]
    pool = _worker_pool(workers) if workers > 1 and len(jobs) > 1 else None
    manifest = None
    try:
        results = pool.imap_unordered(_convert_job, jobs) if pool else map(_convert_job, jobs)
        for bag, report, error in tqdm(results, total=len(jobs), unit="source", desc=f"convert {kind}",
                                       disable=not progress):
            if error is None:
                reports.append(report)
                continue
            failures[str(bag)] = error
            if not keep_going:
                raise InputError(error)
    finally:
        if pool is not None:
            pool.terminate()
        # The manifest always lists every finished shard, also when a later source failed (the
        # folder is refused until the conversion finishes, but resuming skips those sources).
        manifest = write_manifest(out) if shard_records(out) else None
        if manifest is None:
            (out / INCOMPLETE).unlink(missing_ok=True)  # nothing written: nothing to resume
    (out / INCOMPLETE).unlink(missing_ok=True)  # every source converted or, with keep_going, reported
    seconds = time.perf_counter() - start
    frames = sum(r.frames for r in reports)
    inputs = sum(r.images_in_bag for r in reports)
    return ConversionReport(str(out), tuple(sorted(r.bag for r in reports)), tuple(skipped), failures, frames,
                            seconds, inputs, inputs / seconds if seconds > 0 else 0.0,
                            frames / seconds if seconds > 0 else 0.0,
                            len(manifest.episodes) if manifest else 0, tuple(sorted(reports, key=lambda r: r.bag)))
