"""The README's first command: roll a model out under counterfactual actions, write a GIF.

Until a trained model ships, the demo uses a freshly initialised small CDNA on
a toy clip (a gripper disc moving by its actions over a textured floor), so it
shows the plumbing (shared context, N candidates, masks), not learned physics.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import build_model
from vidpred_ros.viz import tile_rows, to_uint8, write_gif


def toy_clip(length: int, size: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames (L, 3, S, S) in [0, 1], states (L, 5) and actions (L-1, 5) of a disc moving by its actions."""
    rng = np.random.default_rng(seed)
    floor = rng.uniform(0.3, 0.6, size=(3, 1, 1)) + 0.1 * rng.standard_normal((3, size, size))
    steps = rng.uniform(-0.04, 0.04, size=(length - 1, 2))
    positions = np.cumsum(np.vstack([rng.uniform(0.3, 0.7, size=(1, 2)), steps]), axis=0).clip(0.1, 0.9)
    yy, xx = np.mgrid[0:size, 0:size] / size
    frames = np.repeat(floor[None], length, axis=0)
    for t, (y, x) in enumerate(positions):
        disc = (yy - y) ** 2 + (xx - x) ** 2 < 0.08 ** 2
        frames[t][:, disc] = np.array([0.9, 0.2, 0.1])[:, None]
    states = np.zeros((length, 5))
    states[:, :2] = positions
    actions = np.zeros((length - 1, 5))
    actions[:, :2] = positions[1:]
    return frames.clip(0, 1).astype(np.float32), states.astype(np.float32), actions.astype(np.float32)


def run_demo(out: Path, horizon: int = 8, seed: int = 0) -> dict[str, Any]:
    """Roll out recorded, zero and 1.5x actions from one context; write GT | each | mask as a GIF."""
    torch.manual_seed(seed)
    config = ModelConfig.for_name("cdna", "small")
    model = build_model(config).eval()
    k = config.context_frames
    frames, states, actions = toy_clip(k + horizon, config.image_size, seed)
    recorded = torch.from_numpy(actions[k - 1:])
    candidates = torch.stack([recorded, torch.zeros_like(recorded), 1.5 * recorded])
    start = time.perf_counter()
    prediction = model.rollout(torch.from_numpy(frames[:k]), torch.from_numpy(states[:k]),
                               torch.from_numpy(actions[:k - 1]), candidates)
    seconds = time.perf_counter() - start
    truth = to_uint8(frames[k:])
    rows = [truth] + [to_uint8(prediction.frames[i].numpy()) for i in range(len(candidates))]
    rows.append(to_uint8(prediction.masks[0, :, :1].numpy()))  # background mask of the recorded actions
    write_gif(out, tile_rows(rows))
    return {"gif": str(out), "model": config.name, "preset": config.preset, "weights": "untrained",
            "columns": ["ground truth", "recorded actions", "zero actions", "1.5x actions", "background mask"],
            "candidates": len(candidates), "horizon": horizon, "rollout_s": seconds}
