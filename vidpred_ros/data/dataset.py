"""The training dataset: windows of L frames over verified shards.

Episodes are split into train and validation deterministically by a hash of
their id, so the split does not change when shards are added. Arrays are
memory-mapped lazily in each process (safe with DataLoader workers), or held
whole in (GPU) memory with ``in_memory=True`` for small datasets.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import torch

from vidpred_ros.data.format import EpisodeEntry, Stats
from vidpred_ros.data.shards import load_manifest, verify
from vidpred_ros.errors import InputError
from vidpred_ros.robot.preprocess import to_model_input

SPLITS = ("train", "val", "all")


def split_key(episode: EpisodeEntry) -> str:
    """The episode's id without the shard's path hash: the split follows the recording, not where it lies."""
    shard, index = episode.id.rsplit("/", 1)
    return f"{shard.rsplit('-', 1)[0]}/{index}"


def split_value(episode_id: str, seed: int = 0) -> float:
    """Where an episode falls in [0, 1): below the validation fraction, it is held out."""
    digest = hashlib.sha256(f"{seed}:{episode_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0 ** 64


def is_validation(episode_id: str, fraction: float, seed: int = 0) -> bool:
    return split_value(episode_id, seed) < fraction


def validation_keys(episodes: tuple[EpisodeEntry, ...], fraction: float, seed: int, min_length: int) -> set[str]:
    """The episodes held out (by ``split_key``): those whose value falls below ``fraction``. Where that holds
    out none long enough for a window (a handful of pushes), the long-enough one of smallest value is, as
    long as another is left to train on."""
    eligible = [split_key(e) for e in episodes if e.length >= min_length and fraction > 0]
    held = {key for key in eligible if is_validation(key, fraction, seed)}
    if not held and len(set(eligible)) >= 2:
        held = {min(eligible, key=lambda key: split_value(key, seed))}
    return held


class ShardDataset(torch.utils.data.Dataset):
    """Sequences of ``sequence_length`` frames: dict(frames (L,3,S,S) float, states (L,D), actions (L-1,A)).

    ``objects`` keeps only the episodes of one object set ("seen" or "novel").
    """

    def __init__(self, root: str | Path, sequence_length: int = 10, split: str = "train",
                 val_fraction: float = 0.05, seed: int = 0, stride: int = 1, in_memory: bool = False,
                 device: str | torch.device = "cpu", check: bool = True, objects: str | None = None):
        self.root = Path(root)
        if split not in SPLITS:
            raise InputError(f"split must be one of {list(SPLITS)}, got {split!r}")
        if sequence_length < 2 or stride < 1:
            raise InputError(f"sequence_length must be >= 2 and stride >= 1, got {sequence_length}, {stride}")
        self.manifest = load_manifest(self.root)
        if check:
            problems = verify(self.root)
            if problems:
                raise InputError(f"{self.root} failed verification: " + "; ".join(problems[:5]))
        self.sequence_length = sequence_length
        windows = []
        held_out = validation_keys(self.manifest.episodes, val_fraction, seed, sequence_length)
        for episode in self.manifest.episodes:
            if objects is not None and episode.object_set != objects:
                continue
            if split != "all" and (split_key(episode) in held_out) != (split == "val"):
                continue
            for offset in range(0, episode.length - sequence_length + 1, stride):
                windows.append((episode.shard, episode.start + offset))
        self.shards = sorted({shard for shard, _ in windows})
        shard_index = {name: i for i, name in enumerate(self.shards)}
        self.windows = np.array([(shard_index[s], start) for s, start in windows], dtype=np.int64).reshape(-1, 2)
        self._arrays: dict[str, list] | None = None
        self._pid = -1
        self.device = torch.device(device)
        self.in_memory = in_memory
        if in_memory and len(self.windows):
            self._load_into_memory()

    def __len__(self) -> int:
        return len(self.windows)

    def _open(self) -> dict[str, list]:
        if self._arrays is None or self._pid != os.getpid():
            self._arrays = {key: [np.load(self.root / name / f"{key}.npy", mmap_mode="r") for name in self.shards]
                            for key in ("frames", "states", "actions")}
            self._pid = os.getpid()
        return self._arrays

    def _load_into_memory(self) -> None:
        """Concatenate the used shards into tensors on ``device``; windows index into them."""
        arrays = self._open()
        offsets = np.cumsum([0] + [len(a) for a in arrays["frames"]])
        self._memory = {key: torch.from_numpy(np.concatenate([np.asarray(a) for a in arrays[key]])).to(self.device)
                        for key in arrays}
        self._memory_starts = torch.from_numpy(offsets[self.windows[:, 0]] + self.windows[:, 1]).to(self.device)

    def batch(self, indices: torch.Tensor | np.ndarray | list[int]) -> dict[str, torch.Tensor]:
        """Many windows at once, without a DataLoader: gathered on ``device`` in memory, or with one
        NumPy gather per shard from the memory-mapped files (then scaled like the in-memory batches)."""
        if not self.in_memory:
            return self._gather(np.asarray(indices, dtype=np.int64).reshape(-1))
        index = torch.as_tensor(indices, device=self.device)
        steps = torch.arange(self.sequence_length, device=self.device)
        rows = self._memory_starts[index][:, None] + steps
        # to_model_input's layout and scale, done on the device.
        frames = self._memory["frames"][rows].permute(0, 1, 4, 2, 3).float().div_(255.0)
        return {"frames": frames, "states": self._memory["states"][rows],
                "actions": self._memory["actions"][rows[:, :-1]]}

    def _gather(self, indices: np.ndarray) -> dict[str, torch.Tensor]:
        arrays, length = self._open(), self.sequence_length
        shards, starts = self.windows[indices, 0], self.windows[indices, 1]
        out = {key: np.empty((len(indices), length - (key == "actions"), *arrays[key][0].shape[1:]),
                             arrays[key][0].dtype) for key in ("frames", "states", "actions")}
        for shard in np.unique(shards):
            chosen = np.flatnonzero(shards == shard)
            rows = starts[chosen, None] + np.arange(length)
            for key in out:
                out[key][chosen] = arrays[key][shard][rows[:, :-1] if key == "actions" else rows]
        frames = torch.from_numpy(out["frames"]).permute(0, 1, 4, 2, 3).float().div_(255.0)
        return {"frames": frames, "states": torch.from_numpy(out["states"]),
                "actions": torch.from_numpy(out["actions"])}

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if self.in_memory:
            return {k: v[0] for k, v in self.batch([index]).items()}
        shard, start = self.windows[index]
        arrays = self._open()
        stop = start + self.sequence_length
        return {"frames": torch.from_numpy(np.ascontiguousarray(to_model_input(arrays["frames"][shard][start:stop]))),
                "states": torch.from_numpy(np.array(arrays["states"][shard][start:stop])),
                "actions": torch.from_numpy(np.array(arrays["actions"][shard][start:stop - 1]))}

    @property
    def stats(self) -> Stats:
        return self.manifest.stats
