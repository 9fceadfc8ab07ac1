"""Training shards: lossless ``.npy`` arrays plus a JSON manifest, readable with NumPy alone.

The layout and every field are in ``vidpred_ros.data.format``. A shard is one
folder, filled under a temporary name and renamed when complete, so no partial
shard exists under a final name; the manifest is rebuilt from the shard
records after every run. The same input gives byte-identical files.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from vidpred_ros import typed_json
from vidpred_ros.data.format import (
    ARRAYS,
    FORMAT,
    INCOMPLETE,
    MANIFEST,
    SHARD_RECORD,
    VERSION,
    Episode,
    EpisodeEntry,
    FileEntry,
    ShardEntry,
    ShardManifest,
    ShardMeta,
    ShardRecord,
    SourceId,
    Stats,
)
from vidpred_ros.errors import InputError
from vidpred_ros.fileio import atomic_directory, atomic_write_text, sha256_file


def shard_name(source: str | Path) -> str:
    """A stable folder name for the shard of one source: its stem plus a hash of its full path."""
    path = Path(source).resolve()
    return f"{path.stem or path.name}-{hashlib.sha256(str(path).encode()).hexdigest()[:8]}"


def _dumps(data: Any) -> str:
    # allow_nan=False: a NaN or infinity is refused, never written as bare (invalid) JSON.
    return json.dumps(typed_json.dump(data), indent=1, sort_keys=True, allow_nan=False) + "\n"


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise InputError(f"{path} is not valid JSON: {error}") from error


def write_shard(out: Path, name: str, episodes: list[Episode], source: SourceId, meta: ShardMeta,
                conversion: dict[str, Any]) -> ShardRecord:
    """Write one shard folder atomically."""
    if not episodes:
        raise InputError(f"{source.path}: no episode to write")
    arrays = {
        "frames": np.concatenate([e.images for e in episodes]).astype(np.uint8),
        "states": np.concatenate([e.states for e in episodes]).astype(np.float32),
        "actions": np.concatenate([e.actions for e in episodes]).astype(np.float32),
        "episodes": np.concatenate([np.full(len(e.images), i, dtype=np.int32) for i, e in enumerate(episodes)]),
    }
    for key in ("states", "actions"):
        if not np.all(np.isfinite(arrays[key])):
            raise InputError(f"{source.path}: non-finite {key}; nothing written")
    starts = np.cumsum([0] + [len(e.images) for e in episodes[:-1]])
    entries = tuple(EpisodeEntry.of(e.info, start=int(s), length=len(e.images))
                    for s, e in zip(starts, episodes, strict=True))
    record = ShardRecord(name, source, meta, conversion, entries)

    def fill(staging: Path) -> None:
        files = {}
        for key, array in arrays.items():
            path = staging / f"{key}.npy"
            np.save(path, array, allow_pickle=False)
            files[f"{key}.npy"] = FileEntry(sha256_file(path), tuple(array.shape), str(array.dtype))
        nonlocal record
        record = dataclasses.replace(record, files=files)
        (staging / SHARD_RECORD).write_text(_dumps(record))

    atomic_directory(out / name, fill)  # replaces a stale shard of a changed source
    return record


def shard_records(out: Path) -> dict[str, ShardRecord]:
    """Finished shards under ``out`` (folders with a shard record), by name."""
    paths = [p for p in sorted(Path(out).glob(f"*/{SHARD_RECORD}")) if not p.parent.name.startswith(".")]
    return {path.parent.name: typed_json.load(ShardRecord, _read_json(path), str(path)) for path in paths}


def write_manifest(out: Path) -> ShardManifest:
    """Rebuild ``manifest.json`` from the finished shards, with state/action statistics."""
    out = Path(out)
    records = shard_records(out)
    if not records:
        raise InputError(f"{out}: no finished shard to put in a manifest")
    metas = {record.meta for record in records.values()}
    if len(metas) != 1:
        raise InputError(f"{out}: shards disagree on image size, rate or vector layouts: "
                         f"{sorted(map(str, metas))}")
    meta = metas.pop()
    states = np.concatenate([np.load(out / n / "states.npy") for n in records])
    actions = np.concatenate([np.load(out / n / "actions.npy") for n in records])
    episodes, shards = [], {}
    for name, record in records.items():
        shards[name] = ShardEntry(record.source, {f"{name}/{f}": entry for f, entry in record.files.items()})
        for index, episode in enumerate(record.episodes):
            episodes.append(EpisodeEntry.of(episode.info, start=episode.start, length=episode.length,
                                            shard=name, id=f"{name}/{index}"))
    manifest = ShardManifest(
        FORMAT, VERSION, meta, frames=int(states.shape[0]), shards=shards, episodes=tuple(episodes),
        stats=Stats(tuple(states.mean(0).tolist()), tuple(states.std(0).tolist()),
                    tuple(actions.mean(0).tolist()), tuple(actions.std(0).tolist())))
    atomic_write_text(out / MANIFEST, _dumps(manifest))
    return manifest


def load_manifest(out: Path) -> ShardManifest:
    path = Path(out) / MANIFEST
    if (Path(out) / INCOMPLETE).exists():
        raise InputError(f"{out}: a conversion into it did not finish (it stopped, or runs now: "
                         f"{out / INCOMPLETE}); run the same conversion again to resume it")
    if not path.is_file():
        raise InputError(f"{out} has no {MANIFEST}: not a shard folder (or the conversion did not finish)")
    raw = _read_json(path)
    if not isinstance(raw, dict) or raw.get("format") != FORMAT or raw.get("version") != VERSION:
        found = (raw.get("format"), raw.get("version")) if isinstance(raw, dict) else type(raw).__name__
        raise InputError(f"{path}: {found!r} is not {FORMAT!r} version {VERSION}")
    manifest = typed_json.load(ShardManifest, raw, str(path))
    broken = [p for p in structure_problems(Path(out), manifest) if "does not list (a stale" not in p]
    if broken:
        # Each problem names its own file.
        raise InputError(broken[0] + (f" (and {len(broken) - 1} more)" if len(broken) > 1 else ""))
    return manifest


def expected_layout(meta: ShardMeta) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Each array's dtype and shape after its row count, as the folder's meta says."""
    size = meta.image_size
    return {"frames": ("uint8", (size, size, 3)), "states": ("float32", (len(meta.state_fields),)),
            "actions": ("float32", (len(meta.action_fields),)), "episodes": ("int32", ())}


def path_problems(out: Path, manifest: ShardManifest) -> list[str]:
    """Names and paths that would lead a reader out of the shard folder: a shard name that is not one plain
    folder name, a file that is not one of its shard's arrays (an absolute path, ``..``), or a link."""
    problems = []
    root = Path(out).resolve()
    for name, shard in manifest.shards.items():
        if not name or name in (".", "..") or name.startswith(".") or "/" in name or "\\" in name:
            problems.append(f"{out / MANIFEST}: shard name {name!r} is not a folder of the shard folder")
            continue
        arrays = {f"{name}/{key}.npy" for key in ARRAYS}
        for relative in shard.files:
            if relative not in arrays:
                problems.append(f"{out / MANIFEST}: shard {name!r} lists {relative!r}, which is not one of its "
                                f"arrays ({', '.join(sorted(arrays))}); refused")
        for path in (Path(out) / name, *(Path(out) / relative for relative in shard.files if relative in arrays)):
            if path.is_symlink() or (path.exists() and not path.resolve().is_relative_to(root)):
                problems.append(f"{path}: a link (or a path out of {out}); shard files must be plain files in "
                                f"the shard folder")
    return problems


def layout_problems(out: Path, manifest: ShardManifest) -> list[str]:
    """Manifest fields that disagree with each other: the arrays' listed shapes and dtypes against the meta
    (image size, vector layouts), the frame count against the arrays, a rate that is not a rate."""
    problems = []
    meta, layout = manifest.meta, expected_layout(manifest.meta)
    if not (meta.image_size > 0 and math.isfinite(meta.frame_rate_hz) and meta.frame_rate_hz > 0):
        problems.append(f"{out / MANIFEST}: meta.image_size={meta.image_size}, meta.frame_rate_hz="
                        f"{meta.frame_rate_hz}: a positive size and rate are needed")
    rows = 0
    for name, shard in manifest.shards.items():
        for key, (dtype, tail) in layout.items():
            entry = shard.files.get(f"{name}/{key}.npy")
            if entry is None:
                continue
            if entry.dtype != dtype or tuple(entry.shape[1:]) != tail or len(entry.shape) != 1 + len(tail):
                wanted = "[rows" + "".join(f", {n}" for n in tail) + "]"
                problems.append(f"{out / MANIFEST}: {name}/{key}.npy is listed as {list(entry.shape)} {entry.dtype}; "
                                f"meta (image_size={meta.image_size}, {len(meta.state_fields)} state and "
                                f"{len(meta.action_fields)} action fields) needs {wanted} {dtype}")
        if f"{name}/frames.npy" in shard.files:
            rows += shard.files[f"{name}/frames.npy"].shape[0]
    if rows != manifest.frames:
        problems.append(f"{out / MANIFEST}: frames={manifest.frames}, but its shards' arrays hold {rows} rows")
    return problems


def structure_problems(out: Path, manifest: ShardManifest) -> list[str]:
    """What the manifest's own structure gets wrong, and shards on disk it does not know."""
    problems = path_problems(out, manifest)
    if problems:
        return problems  # nothing else is read from a manifest that points outside its folder
    problems += layout_problems(out, manifest)
    for name, shard in manifest.shards.items():
        listed = {relative.split("/", 1)[1] for relative in shard.files}
        missing = sorted(f"{key}.npy" for key in ARRAYS if f"{key}.npy" not in listed)
        if missing:
            problems.append(f"{out / name}: the manifest lists no {', '.join(missing)}")
        rows = {shard.files[f"{name}/{key}.npy"].shape[0] for key in ARRAYS if f"{name}/{key}.npy" in shard.files}
        if len(rows) > 1:
            problems.append(f"{out / name}: the manifest gives its arrays different lengths {sorted(rows)}")
    for index, episode in enumerate(manifest.episodes):
        shard = manifest.shards.get(episode.shard)
        if shard is None:
            problems.append(f"{out / MANIFEST}: episodes[{index}] names shard {episode.shard!r}, "
                            "which it does not list")
            continue
        rows = shard.files.get(f"{episode.shard}/frames.npy")
        length = rows.shape[0] if rows else 0
        if episode.start < 0 or episode.length < 1 or episode.start + episode.length > length:
            problems.append(f"{out / MANIFEST}: episodes[{index}] spans rows [{episode.start}, "
                            f"{episode.start + episode.length}) of {episode.shard}, which has {length}")
    for name in manifest.shards:  # the episodes of one shard are disjoint row ranges
        spans = sorted((e.start, e.start + e.length, i) for i, e in enumerate(manifest.episodes) if e.shard == name)
        for (_, end, first), (start, _, second) in zip(spans, spans[1:], strict=False):
            if start < end:
                problems.append(f"{out / MANIFEST}: episodes[{first}] and episodes[{second}] overlap in rows "
                                f"[{start}, {end}) of {name}")
    problems += stats_problems(out / MANIFEST, manifest)
    on_disk = {p.parent.name for p in Path(out).glob(f"*/{SHARD_RECORD}") if not p.parent.name.startswith(".")}
    for name in sorted(on_disk - set(manifest.shards)):
        problems.append(f"{out / name}: a finished shard the manifest does not list (a stale manifest?)")
    for name in sorted(set(manifest.shards) - on_disk):
        problems.append(f"{out / name / SHARD_RECORD}: missing (the manifest lists the shard)")
    return problems


def stats_problems(where: Path, manifest: ShardManifest) -> list[str]:
    """Statistics a trainer cannot normalise by: of the wrong length, not finite, or negative spreads."""
    problems = []
    dims = {"state": len(manifest.meta.state_fields), "action": len(manifest.meta.action_fields)}
    for prefix, dim in dims.items():
        for kind in ("mean", "std"):
            values = np.asarray(getattr(manifest.stats, f"{prefix}_{kind}"), dtype=np.float64)
            if values.shape != (dim,):
                problems.append(f"{where}: stats.{prefix}_{kind} has {values.size} values, the layout {dim}")
            elif not np.all(np.isfinite(values)) or (kind == "std" and np.any(values < 0)):
                problems.append(f"{where}: stats.{prefix}_{kind} = {values.tolist()} is not usable (not finite, "
                                f"or a negative spread)")
    return problems


def content_problems(out: Path, manifest: ShardManifest) -> list[str]:
    """What the arrays themselves say against the manifest and the shard records: every shard record agrees
    with the manifest, each episode's rows carry its index in episodes.npy and together cover the arrays, and
    the statistics are those of the arrays."""
    problems = []
    states, actions = [], []
    for name, shard in manifest.shards.items():
        listed = [e for e in manifest.episodes if e.shard == name]
        try:
            record = typed_json.load(ShardRecord, _read_json(out / name / SHARD_RECORD), str(out / name / SHARD_RECORD))
        except (InputError, OSError) as error:
            problems.append(str(error))
            continue
        recorded, listed_rows = [(e.start, e.length) for e in record.episodes], [(e.start, e.length) for e in listed]
        if recorded != listed_rows:
            problems.append(f"{out / name / SHARD_RECORD}: its episodes {recorded[:8]} are not the manifest's "
                            f"{listed_rows[:8]}")
        if {f"{name}/{f}": entry for f, entry in record.files.items()} != shard.files:
            problems.append(f"{out / name / SHARD_RECORD}: its files' hashes are not the manifest's")
        if record.meta != manifest.meta:
            problems.append(f"{out / name / SHARD_RECORD}: its meta {record.meta} is not the manifest's "
                            f"{manifest.meta}")
        try:
            rows = np.load(out / name / "episodes.npy", allow_pickle=False)
            states.append(np.load(out / name / "states.npy", allow_pickle=False))
            actions.append(np.load(out / name / "actions.npy", allow_pickle=False))
        except (OSError, ValueError) as error:
            problems.append(f"{out / name}: {error}")
            continue
        covered = np.zeros(len(rows), dtype=bool)
        for index, episode in enumerate(record.episodes):
            span = rows[episode.start:episode.start + episode.length]
            if span.size != episode.length or np.any(span != index):
                problems.append(f"{out / name}: episode {index} is rows [{episode.start}, "
                                f"{episode.start + episode.length}), but episodes.npy puts episode {index} at rows "
                                f"{np.flatnonzero(rows == index)[[0, -1]].tolist() if np.any(rows == index) else []}")
            covered[episode.start:episode.start + episode.length] = True
        if not covered.all():
            problems.append(f"{out / name}: {int((~covered).sum())} rows belong to no episode")
    if states and not problems:
        states, actions = np.concatenate(states), np.concatenate(actions)
        stats = manifest.stats
        for label, data, mean, std in (("state", states, stats.state_mean, stats.state_std),
                                       ("action", actions, stats.action_mean, stats.action_std)):
            if not (np.allclose(data.mean(0), mean, rtol=1e-5, atol=1e-7) and
                    np.allclose(data.std(0), std, rtol=1e-5, atol=1e-7)):
                problems.append(f"{out / MANIFEST}: stats.{label}_mean/std are not those of the shards' {label}s "
                                f"(mean {np.round(data.mean(0), 6).tolist()}, std {np.round(data.std(0), 6).tolist()})")
    return problems


def verify(out: Path) -> list[str]:
    """Every problem found: structure, missing files, hash, shape or dtype mismatches, then (where the files are
    whole) what their contents say against the manifest and shard records. Empty when all is well."""
    out = Path(out)
    manifest = load_manifest(out)
    problems = structure_problems(out, manifest)
    for shard in manifest.shards.values():
        for relative, expected in shard.files.items():
            path = out / relative
            if not path.is_file():
                problems.append(f"{path}: missing")
                continue
            digest = sha256_file(path)
            if digest != expected.sha256:
                problems.append(f"{path}: sha256 {digest[:12]}... does not match the manifest's "
                                f"{expected.sha256[:12]}...")
                continue
            array = np.load(path, mmap_mode="r", allow_pickle=False)
            if tuple(array.shape) != expected.shape or str(array.dtype) != expected.dtype:
                problems.append(f"{path}: shape {list(array.shape)} dtype {array.dtype}, manifest says "
                                f"{list(expected.shape)} {expected.dtype}")
    return problems or content_problems(out, manifest)


def load_episode(out: Path, index: int) -> Episode:
    """Episode ``index`` of the manifest (images uint8, states, actions)."""
    episodes = load_manifest(out).episodes
    if not 0 <= index < len(episodes):
        raise InputError(f"--episode {index} is out of range: {out} has {len(episodes)} episodes")
    return read_episode(out, episodes[index])


def read_episode(out: Path, entry: EpisodeEntry) -> Episode:
    """The arrays of one row of a manifest's episode table."""
    rows = slice(entry.start, entry.start + entry.length)
    arrays = {key: np.array(np.load(Path(out) / entry.shard / f"{key}.npy", mmap_mode="r")[rows])
              for key in ("frames", "states", "actions")}
    return Episode(arrays["frames"], arrays["states"], arrays["actions"], entry.info)
