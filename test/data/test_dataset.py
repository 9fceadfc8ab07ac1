"""The training dataset over shards: windows, split, in-memory batches, workers, verification."""

from pathlib import Path

import numpy as np
import pytest
import torch

from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import convert_all
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.errors import InputError


@pytest.fixture
def shards(write_bag, tmp_path: Path) -> Path:
    bags = [write_bag(f"b{i}", pushes=3) for i in range(2)]
    out = tmp_path / "shards"
    convert_all(bags, out, ConversionOptions(image_size=16), progress=False)
    return out


def test_windows_and_deterministic_disjoint_split(shards: Path) -> None:
    every = ShardDataset(shards, sequence_length=10, split="all")
    assert len(every) == 6 * (21 - 10 + 1)
    train = ShardDataset(shards, sequence_length=10, split="train", val_fraction=0.5)
    val = ShardDataset(shards, sequence_length=10, split="val", val_fraction=0.5)
    assert len(train) + len(val) == len(every)
    again = ShardDataset(shards, sequence_length=10, split="val", val_fraction=0.5)
    assert np.array_equal(again.windows, val.windows)
    assert len(ShardDataset(shards, sequence_length=10, split="val", val_fraction=0.0)) == 0
    assert len(ShardDataset(shards, sequence_length=10, split="train", val_fraction=1.0)) == 0
    sample = every[0]
    assert sample["frames"].shape == (10, 3, 16, 16) and sample["frames"].dtype == torch.float32
    assert sample["states"].shape == (10, 5) and sample["actions"].shape == (9, 5)
    assert 0 <= sample["frames"].min() and sample["frames"].max() <= 1


def test_in_memory_batches_equal_lazy_samples(shards: Path) -> None:
    lazy = ShardDataset(shards, sequence_length=8, split="all")
    memory = ShardDataset(shards, sequence_length=8, split="all", in_memory=True)
    batch = memory.batch(torch.tensor([0, 5, len(memory) - 1]))
    for row, index in enumerate([0, 5, len(lazy) - 1]):
        for key in ("frames", "states", "actions"):
            torch.testing.assert_close(batch[key][row], lazy[index][key])


def test_dataloader_with_two_workers(shards: Path) -> None:
    data = ShardDataset(shards, sequence_length=10, split="all")
    loader = torch.utils.data.DataLoader(data, batch_size=8, num_workers=2, shuffle=False)
    batches = list(loader)
    assert sum(len(b["frames"]) for b in batches) == len(data)
    torch.testing.assert_close(batches[0]["frames"][3], data[3]["frames"])


def test_opening_verifies_the_manifest(shards: Path) -> None:
    target = sorted(shards.glob("*/actions.npy"))[0]
    data = bytearray(target.read_bytes())
    data[-2] ^= 1
    target.write_bytes(bytes(data))
    with pytest.raises(InputError, match="failed verification"):
        ShardDataset(shards)
    with pytest.raises(InputError, match="no manifest.json"):
        ShardDataset(shards / "nothing")
