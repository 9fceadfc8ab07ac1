"""`vidpred bench-loader`: samples per second of the training data loader."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.options import check, option


@dataclass(frozen=True)
class LoaderBenchOptions:
    sequence_length: int = option(10, "frames per training window", low=2)
    batch_size: int = option(32, "windows per batch", low=1)
    workers: int = option(0, "DataLoader worker processes (lazy mode)", low=0)
    in_memory: bool = option(False, "hold the shards in memory and gather batches there")
    batches: int = option(50, "batches drawn", low=1)

    def __post_init__(self) -> None:
        check(self)


def benchmark_loader(root: str | Path, options: LoaderBenchOptions = LoaderBenchOptions(),
                     seed: int = 0) -> dict[str, Any]:
    """Samples per second drawn in shuffled batches, through a DataLoader or in-memory gathers."""
    o = options
    data = ShardDataset(root, sequence_length=o.sequence_length, split="all", in_memory=o.in_memory)
    generator = torch.Generator().manual_seed(seed)
    start = time.perf_counter()
    drawn = 0
    if o.in_memory:
        for _ in range(o.batches):
            batch = data.batch(torch.randint(len(data), (o.batch_size,), generator=generator))
            drawn += len(batch["frames"])
    else:
        loader = torch.utils.data.DataLoader(data, batch_size=o.batch_size, shuffle=True, num_workers=o.workers,
                                             generator=generator, persistent_workers=False)
        for index, batch in enumerate(loader):
            drawn += len(batch["frames"])
            if index + 1 == o.batches:
                break
    seconds = time.perf_counter() - start
    return {"dir": str(root), "windows": len(data), "sequence_length": o.sequence_length,
            "batch_size": o.batch_size, "workers": o.workers, "in_memory": o.in_memory, "samples": drawn,
            "seconds": seconds, "samples_per_s": drawn / seconds}
