"""The README's first command: roll a model out under counterfactual actions, write a GIF.

It reads the first novel-object push of the shipped sample bag, preprocesses
it like every other stage, and rolls the model out from its context frames
under the recorded actions, no motion, and 1.5x the recorded motion. Until a
trained model ships, the model is a freshly initialised small CDNA, so the
demo shows the machinery (bag, preprocessing, one shared context, N
candidates, masks), not learned physics.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vidpred_ros.data.bags import ConversionOptions, read_episodes
from vidpred_ros.data.preprocess import to_model_input
from vidpred_ros.errors import InputError
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import build_model
from vidpred_ros.viz import tile_rows, to_uint8, write_gif

SAMPLE_BAG = Path(__file__).resolve().parents[1] / "bags" / "sample_novel"


def counterfactuals(recorded: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(3, T, A): the recorded commanded poses, holding still at origin, and 1.5x the motion from origin."""
    return np.stack([recorded, np.broadcast_to(origin, recorded.shape), origin + 1.5 * (recorded - origin)])


def run_demo(out: Path, bag: Path | None = None, horizon: int = 8, seed: int = 0) -> dict[str, Any]:
    """Roll out recorded, zero and 1.5x actions from one context; write GT | each | mask as a GIF."""
    bag = bag or SAMPLE_BAG
    torch.manual_seed(seed)
    config = ModelConfig.for_name("cdna", "small")
    model = build_model(config).eval()
    k = config.context_frames
    episodes, _ = read_episodes(bag, ConversionOptions(image_size=config.image_size, min_frames=k + horizon))
    if not episodes:
        raise InputError(f"bag {bag} holds no push of {k} context + {horizon} frames")
    push = episodes[0]
    frames = to_model_input(push.images[:k + horizon])
    states, actions = push.states, push.actions
    candidates = torch.from_numpy(counterfactuals(actions[k - 1:k - 1 + horizon], states[k - 1]).astype(np.float32))
    start = time.perf_counter()
    prediction = model.rollout(torch.from_numpy(frames[:k]), torch.from_numpy(states[:k]),
                               torch.from_numpy(actions[:k - 1]), candidates)
    seconds = time.perf_counter() - start
    rows = [to_uint8(frames[k:])] + [to_uint8(prediction.frames[i].numpy()) for i in range(len(candidates))]
    rows.append(to_uint8(prediction.masks[0, :, :1].numpy()))  # background mask under the recorded actions
    write_gif(out, tile_rows(rows))
    return {"gif": str(out), "bag": str(bag), "push": push.info.get("push", {}),
            "model": config.name, "preset": config.preset, "weights": "untrained",
            "columns": ["ground truth", "recorded actions", "zero actions", "1.5x actions", "background mask"],
            "candidates": len(candidates), "horizon": horizon, "rollout_s": seconds}
