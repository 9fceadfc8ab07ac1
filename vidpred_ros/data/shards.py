"""Training shards: lossless ``.npy`` arrays plus a JSON manifest, readable with NumPy alone.

```
DIR/manifest.json            written last: every file's sha256, shape, dtype; episodes; statistics
DIR/<shard>/frames.npy       (N, S, S, 3) uint8, preprocessed images of all episodes, concatenated
DIR/<shard>/states.npy       (N, state_dim) float32
DIR/<shard>/actions.npy      (N, action_dim) float32, action t moves frame t to frame t+1
DIR/<shard>/episodes.npy     (N,) int32, the episode (within the shard) of each frame
DIR/<shard>/shard.json       the shard's own record (source, episodes, file hashes)
```

A shard is one folder, filled under a temporary name and renamed when complete,
so no partial shard exists under a final name; the manifest is rebuilt from
the shard records after every run. The same input gives byte-identical files.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from vidpred_ros.errors import InputError
from vidpred_ros.fileio import atomic_directory, atomic_write_text, sha256_file

MANIFEST = "manifest.json"
SHARD_RECORD = "shard.json"
FORMAT = "vidpred-shards"
VERSION = 1
ARRAYS = ("frames", "states", "actions", "episodes")


def episode_field(episode: dict, key: str):
    """A manifest episode's field, also when it came from a bag's push event (e.g. "objects")."""
    return episode.get(key, (episode.get("push") or {}).get(key))


def shard_name(source: str | Path) -> str:
    """A stable folder name for the shard of one source: its stem plus a hash of its full path."""
    path = Path(source).resolve()
    return f"{path.stem or path.name}-{hashlib.sha256(str(path).encode()).hexdigest()[:8]}"


def _dumps(data: Any) -> str:
    return json.dumps(data, indent=1, sort_keys=True) + "\n"


def write_shard(out: Path, name: str, episodes: list, source: dict[str, Any], meta: dict[str, Any]) -> dict:
    """Write one shard folder atomically. episodes: objects with images, states, actions, info."""
    if not episodes:
        raise InputError(f"{source.get('path', name)}: no episode to write")
    arrays = {
        "frames": np.concatenate([e.images for e in episodes]).astype(np.uint8),
        "states": np.concatenate([e.states for e in episodes]).astype(np.float32),
        "actions": np.concatenate([e.actions for e in episodes]).astype(np.float32),
        "episodes": np.concatenate([np.full(len(e.images), i, dtype=np.int32) for i, e in enumerate(episodes)]),
    }
    starts = np.cumsum([0] + [len(e.images) for e in episodes[:-1]])
    record = {"name": name, "source": source, **meta,
              "episodes": [{"start": int(s), "length": len(e.images), **e.info} for s, e in zip(starts, episodes)]}

    def fill(staging: Path) -> None:
        files = {}
        for key, array in arrays.items():
            path = staging / f"{key}.npy"
            np.save(path, array, allow_pickle=False)
            files[f"{key}.npy"] = {"sha256": sha256_file(path), "shape": list(array.shape), "dtype": str(array.dtype)}
        record["files"] = files
        (staging / SHARD_RECORD).write_text(_dumps(record))

    atomic_directory(out / name, fill)  # replaces a stale shard of a changed source
    return record


def shard_records(out: Path) -> dict[str, dict]:
    """Finished shards under ``out`` (folders with a shard record), by name."""
    records = {}
    for path in sorted(Path(out).glob(f"*/{SHARD_RECORD}")):
        if not path.parent.name.startswith("."):
            records[path.parent.name] = json.loads(path.read_text())
    return records


def write_manifest(out: Path) -> dict:
    """Rebuild ``manifest.json`` from the finished shards, with state/action statistics."""
    out = Path(out)
    records = shard_records(out)
    if not records:
        raise InputError(f"{out}: no finished shard to put in a manifest")
    metas = {json.dumps({k: r[k] for k in ("image_size", "frame_rate_hz", "state_dim", "action_dim")},
                        sort_keys=True) for r in records.values()}
    if len(metas) != 1:
        raise InputError(f"{out}: shards disagree on image size, rate or vector sizes: {sorted(metas)}")
    meta = json.loads(metas.pop())
    states = np.concatenate([np.load(out / n / "states.npy") for n in records])
    actions = np.concatenate([np.load(out / n / "actions.npy") for n in records])
    episodes, shards = [], {}
    for name, record in records.items():
        shards[name] = {"source": record["source"],
                        "files": {f"{name}/{f}": info for f, info in record["files"].items()}}
        for index, episode in enumerate(record["episodes"]):
            episodes.append({"id": f"{name}/{index}", "shard": name, **episode})
    manifest = {
        "format": FORMAT, "version": VERSION, **meta,
        "frames": int(states.shape[0]), "shards": shards, "episodes": episodes,
        "stats": {"state_mean": states.mean(0).tolist(), "state_std": states.std(0).tolist(),
                  "action_mean": actions.mean(0).tolist(), "action_std": actions.std(0).tolist()},
    }
    atomic_write_text(out / MANIFEST, _dumps(manifest))
    return manifest


def load_manifest(out: Path) -> dict:
    path = Path(out) / MANIFEST
    if not path.is_file():
        raise InputError(f"{out} has no {MANIFEST}: not a shard folder (or the conversion did not finish)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise InputError(f"{path} is not valid JSON: {error}") from error
    if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
        raise InputError(f"{path}: format {manifest.get('format')!r} version {manifest.get('version')!r} "
                         f"is not {FORMAT!r} version {VERSION}")
    return manifest


def verify(out: Path) -> list[str]:
    """Every problem found: missing files, hash, shape or dtype mismatches. Empty when all is well."""
    out = Path(out)
    manifest = load_manifest(out)
    problems = []
    for shard in manifest["shards"].values():
        for relative, expected in shard["files"].items():
            path = out / relative
            if not path.is_file():
                problems.append(f"{path}: missing")
                continue
            digest = sha256_file(path)
            if digest != expected["sha256"]:
                problems.append(f"{path}: sha256 {digest[:12]}... does not match the manifest's "
                                f"{expected['sha256'][:12]}...")
                continue
            array = np.load(path, mmap_mode="r", allow_pickle=False)
            if list(array.shape) != expected["shape"] or str(array.dtype) != expected["dtype"]:
                problems.append(f"{path}: shape {list(array.shape)} dtype {array.dtype}, manifest says "
                                f"{expected['shape']} {expected['dtype']}")
    return problems


def load_episode(out: Path, index: int):
    """Episode ``index`` of the manifest as an Episode (images uint8, states, actions)."""
    from vidpred_ros.data.bags import Episode

    episodes = load_manifest(out)["episodes"]
    if not 0 <= index < len(episodes):
        raise InputError(f"--episode {index} is out of range: {out} has {len(episodes)} episodes")
    entry = episodes[index]
    rows = slice(entry["start"], entry["start"] + entry["length"])
    arrays = {key: np.load(Path(out) / entry["shard"] / f"{key}.npy", mmap_mode="r")[rows]
              for key in ("frames", "states", "actions")}
    return Episode(np.array(arrays["frames"]), np.array(arrays["states"]), np.array(arrays["actions"]), entry)
