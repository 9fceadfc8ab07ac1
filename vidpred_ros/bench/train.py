"""`vidpred bench-train`: the trainer's samples/s against pure forward + backward + Adam steps."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from vidpred_ros.bench.timing import timer
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.model.device import autocast, precision_on, resolve_device
from vidpred_ros.model.network import build_model
from vidpred_ros.options import check, option


@dataclass(frozen=True)
class TrainBenchOptions:
    config: str = option("cdna-small-cpu", "training settings: a shipped name or a YAML file")
    iterations: int = option(8, "timed iterations per measurement (after two untimed)", low=1)

    def __post_init__(self) -> None:
        check(self)


def benchmark_training(data: str | Path, options: TrainBenchOptions = TrainBenchOptions(),
                       overrides: list[str] = (), progress: bool = False, **settings: Any) -> dict[str, Any]:
    """The trainer's samples/s against pure forward + backward + Adam steps on one fixed batch, with the
    shards lazy (read from disk, ``workers`` threads ahead) and in memory: what feeding the model costs.
    ``overrides`` are the command line's key=value words, ``settings`` typed training settings."""
    import tempfile

    from vidpred_ros.train.config import TrainConfig
    from vidpred_ros.train.loop import train

    base = TrainConfig.load(options.config, overrides, data=str(data), **settings)
    n = options.iterations
    rows = {}
    for in_memory in (False, True):
        config = dataclasses.replace(base, in_memory=in_memory, iterations=n + 2, val_every=10**9,
                                     checkpoint_every=10**9, image_every=10**9, log_every=10**9)
        with tempfile.TemporaryDirectory() as folder:
            config = dataclasses.replace(config, out=str(Path(folder) / "run"))
            if progress:
                print(f"bench-train: the trainer, shards {'in memory' if in_memory else 'lazy'} "
                      f"({n} timed iterations)", file=sys.stderr, flush=True)
            warm = train(dataclasses.replace(config, iterations=2), progress=False)
            timed = train(config, resume=True, progress=progress)
        if progress:
            print(f"bench-train: pure forward + backward + Adam on one batch ({n} iterations)", file=sys.stderr,
                  flush=True)
        pure = pure_training_seconds(data, config, n)
        pure_rate = n * config.batch_size / pure
        rows["in_memory" if in_memory else "lazy"] = {
            "trainer_samples_per_s": timed.samples_per_s, "pure_samples_per_s": pure_rate,
            "fraction_of_pure": timed.samples_per_s / pure_rate, "workers": 0 if in_memory else config.workers,
            "warm_up_s": warm.seconds}
    return {"data": str(data), "config": options.config, "model": f"{base.model}/{base.preset}",
            "batch_size": base.batch_size, "iterations": n, "threads": torch.get_num_threads(), "results": rows}


def pure_training_seconds(data: str | Path, config, steps: int) -> float:
    """``steps`` forward + backward + Adam steps of the run's model on one fixed batch held on the device: the
    median step's seconds, times ``steps``."""
    from vidpred_ros.train.loop import model_config_for, sequence_loss

    device = resolve_device(config.device)
    dataset = ShardDataset(data, config.sequence_length, "train", config.val_fraction, config.seed,
                           in_memory=True, device=device)
    torch.manual_seed(config.seed)
    precision = precision_on(device, "bf16" if config.bf16 else "fp32")
    model = build_model(model_config_for(config, dataset)).to(device).train().lay_out_for(precision)  # as trained
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    batch = dataset.batch(torch.arange(config.batch_size) % len(dataset))
    mixed = autocast(device, precision)

    def step() -> None:
        with mixed:
            out = model(batch["frames"], batch["states"], batch["actions"], num_ground_truth=config.batch_size // 2,
                        generator=torch.Generator().manual_seed(0))
        loss = sequence_loss(out, batch["frames"], batch["states"], config.context_frames,
                             config.state_loss_weight)[0]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    return timer(device)(step, 2, steps) * steps

