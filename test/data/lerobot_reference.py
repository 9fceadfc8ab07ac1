"""LeRobot's own code as the reference for the LeRobot import and export, run by the Python of an environment
where ``lerobot`` is installed (``VIDPRED_LEROBOT_PYTHON``; .ci/run makes one, docs/data.md says how).

    python lerobot_reference.py write ROOT TRUTH.npz --storage video|image --episodes N --fps F
        a dataset written by lerobot's LeRobotDataset.create / add_frame / save_episode / finalize, with an
        SO-100 arm's feature names; TRUTH.npz holds what was written
    python lerobot_reference.py load ROOT OUT.npz
        every frame of ROOT as lerobot's LeRobotDataset loads it
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

#: The joint names of an SO-100 arm as LeRobot's so100_follower names its features.
JOINTS = ("shoulder_pan.pos", "shoulder_lift.pos", "elbow_flex.pos", "wrist_flex.pos", "wrist_roll.pos",
          "gripper.pos")
CAMERA = "observation.images.front"
HEIGHT, WIDTH = 96, 128


def scene(frame: int, episode: int) -> np.ndarray:
    """A smooth picture that moves from frame to frame (a codec's worst case is noise; a camera sees this)."""
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    cx, cy = 30 + 2.5 * frame + 7 * episode, 40 + 10 * np.sin(frame / 4 + episode)
    blob = np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / 120.0)
    image = np.stack([60 + 150 * blob, 90 + 0.8 * x + 60 * blob, 160 - 0.6 * y + 10 * blob], axis=-1)
    return np.clip(image, 0, 255).astype(np.uint8)


def write(root: Path, truth: Path, storage: str, episodes: int, fps: int) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        CAMERA: {"dtype": storage, "shape": (HEIGHT, WIDTH, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (len(JOINTS),), "names": list(JOINTS)},
        "action": {"dtype": "float32", "shape": (len(JOINTS),), "names": list(JOINTS)},
    }
    dataset = LeRobotDataset.create("vidpred/reference", fps=fps, features=features, root=root,
                                    robot_type="so100_follower", use_videos=storage == "video")
    rng = np.random.default_rng(0)
    images, states, actions, index = [], [], [], []
    for episode in range(episodes):
        state = rng.uniform(-30, 30, len(JOINTS)).astype(np.float32)
        for frame in range(12 + 5 * episode):
            action = (state + rng.normal(0, 2, len(JOINTS))).astype(np.float32)
            image = scene(frame, episode)
            dataset.add_frame({CAMERA: image, "observation.state": state, "action": action,
                               "task": f"push the block {'left' if episode % 2 else 'right'}"})
            images.append(image)
            states.append(state)
            actions.append(action)
            index.append(episode)
            state = (0.7 * state + 0.3 * action).astype(np.float32)
        dataset.save_episode()
    dataset.finalize()
    np.savez(truth, images=np.stack(images), states=np.stack(states), actions=np.stack(actions),
             episode_index=np.array(index))


def load(root: Path, out: Path) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(json.loads((root / "meta" / "info.json").read_text()).get("repo_id", "local/dataset"),
                             root=root)
    camera = dataset.meta.camera_keys[0]
    items = [dataset[i] for i in range(len(dataset))]
    images = np.stack([(item[camera].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8) for item in items])
    np.savez(out, images=images, states=np.stack([item["observation.state"].numpy() for item in items]),
             actions=np.stack([item["action"].numpy() for item in items]),
             episode_index=np.array([int(item["episode_index"]) for item in items]),
             timestamps=np.array([float(item["timestamp"]) for item in items]),
             tasks=np.array([item["task"] for item in items]), fps=dataset.fps,
             camera=camera, state_names=np.array(dataset.features["observation.state"]["names"]))


def main() -> None:
    parser = argparse.ArgumentParser()
    verbs = parser.add_subparsers(dest="verb", required=True)
    w = verbs.add_parser("write")
    w.add_argument("root", type=Path)
    w.add_argument("truth", type=Path)
    w.add_argument("--storage", choices=("video", "image"), required=True)
    w.add_argument("--episodes", type=int, default=3)
    w.add_argument("--fps", type=int, default=30)
    ld = verbs.add_parser("load")
    ld.add_argument("root", type=Path)
    ld.add_argument("out", type=Path)
    args = parser.parse_args()
    if args.verb == "write":
        write(args.root, args.truth, args.storage, args.episodes, args.fps)
    else:
        load(args.root, args.out)


if __name__ == "__main__":
    main()
