"""Sources to training shards: `vidpred bag2shards` and `vidpred import-tfrecord`.

One shard per source (a bag, or a TFRecord file). A rerun skips sources whose
shard is finished (same path and size); a failed source leaves nothing behind;
with ``keep_going`` the others are still converted and the failures reported.
The manifest is written last.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from vidpred_ros.data.bags import ConversionOptions, read_episodes
from vidpred_ros.data.tfrecord_import import FORMATS, read_tfrecord
from vidpred_ros.data.shards import shard_name, shard_records, write_manifest, write_shard
from vidpred_ros.data.vectors import VECTOR_DIM
from vidpred_ros.errors import InputError


def bag_source(bag: Path) -> dict[str, Any]:
    """What identifies a bag for resuming: its path as given and its total size in bytes."""
    files = [bag] if bag.is_file() else sorted(p for p in bag.rglob("*") if p.is_file())
    return {"path": str(bag), "bytes": sum(p.stat().st_size for p in files)}


def read_source(kind: str, source: Path, options: ConversionOptions) -> tuple[list, dict[str, Any], dict]:
    """Episodes, report and shard metadata of one source; kind is "bag" or a TFRecord format."""
    if kind == "bag":
        episodes, report = read_episodes(source, options)
        dims = {"state_dim": VECTOR_DIM, "action_dim": VECTOR_DIM}
    elif kind in FORMATS:
        fmt = FORMATS[kind]
        episodes = read_tfrecord(source, fmt, options.image_size)
        report = {"bag": str(source), "episodes": len(episodes), "frames": int(sum(len(e.images) for e in episodes)),
                  "images_in_bag": int(sum(len(e.images) for e in episodes))}
        dims = {"state_dim": fmt.state_dim, "action_dim": fmt.action_dim}
    else:
        raise InputError(f"unknown source kind {kind!r}; choose bag or one of {sorted(FORMATS)}")
    conversion = {k: v for k, v in dataclasses.asdict(options).items() if k != "topics"} if kind == "bag" else {}
    return episodes, report, {"image_size": options.image_size, "frame_rate_hz": options.rate_hz, **dims,
                              "conversion": {"kind": kind, **conversion}}


def convert_source(kind: str, source: Path, out: Path, options: ConversionOptions) -> dict[str, Any]:
    """Convert one source into its shard; returns its report."""
    start = time.perf_counter()
    episodes, report, meta = read_source(kind, source, options)
    if not episodes:
        raise InputError(f"{kind} {source}: no synchronised push of at least {options.min_frames} frames "
                         f"(dropped {report.get('dropped_grid_points', 0)} grid points)")
    write_shard(out, shard_name(source), episodes, bag_source(source), meta)
    return {**report, "seconds": time.perf_counter() - start}


def _convert_job(job: tuple[str, Path, Path, ConversionOptions]) -> tuple[Path, dict | None, str | None]:
    kind, source, out, options = job
    try:
        return source, convert_source(kind, source, out, options), None
    except InputError as error:
        return source, None, str(error)


def convert_all(sources: list[Path], out: Path, options: ConversionOptions = ConversionOptions(), workers: int = 1,
                keep_going: bool = False, progress: bool = True, kind: str = "bag") -> dict[str, Any]:
    """Convert sources (bags, or TFRecord files of format ``kind``) into shards under ``out``."""
    out = Path(out)
    sources = [Path(b) for b in sources]
    if not sources:
        raise InputError("no input file or bag given")
    if workers <= 0:
        raise InputError(f"workers must be positive, got {workers}")
    out.mkdir(parents=True, exist_ok=True)
    finished = shard_records(out)
    todo, skipped = [], []
    for bag in sources:
        record = finished.get(shard_name(bag))
        if record is not None and bag.exists() and record["source"] == bag_source(bag):
            skipped.append(str(bag))
        else:
            todo.append(bag)
    start = time.perf_counter()
    reports, failures = [], {}
    jobs = [(kind, bag, out, options) for bag in todo]
    pool = multiprocessing.get_context("spawn").Pool(workers) if workers > 1 and len(jobs) > 1 else None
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
    seconds = time.perf_counter() - start
    manifest = write_manifest(out) if shard_records(out) else None
    frames = sum(r["frames"] for r in reports)
    inputs = sum(r["images_in_bag"] for r in reports)
    return {"out": str(out), "converted": sorted(r["bag"] for r in reports), "skipped": skipped,
            "failed": failures, "frames": frames, "seconds": seconds,
            "input_images": inputs, "input_images_per_s": inputs / seconds if seconds > 0 else 0.0,
            "frames_per_s": frames / seconds if seconds > 0 else 0.0,
            "episodes_total": len(manifest["episodes"]) if manifest else 0,
            "reports": sorted(reports, key=lambda r: r["bag"])}
