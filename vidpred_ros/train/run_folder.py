"""The layout of a training run's folder, owned here for the trainer, the claims and the users.

```
RUN/config.json                               the run's settings: --resume without --config starts from them
RUN/tensorboard/                              scalars and images
RUN/checkpoints/step-00001200/model.safetensors     weights + model config: alone rebuilds the model
RUN/checkpoints/step-00001200/trainer.safetensors   Adam state and step, for --resume
RUN/checkpoints/last                          names the newest step folder
```
"""

from __future__ import annotations

from pathlib import Path

from vidpred_ros.fileio import atomic_write_text

MODEL_FILE = "model.safetensors"
TRAINER_FILE = "trainer.safetensors"
LAST = "last"
KEEP = 2


class RunFolder:
    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.checkpoints = self.root / "checkpoints"
        self.config = self.root / "config.json"
        self.tensorboard = self.root / "tensorboard"

    def step_folder(self, step: int) -> Path:
        return self.checkpoints / f"step-{step:08d}"

    def latest(self) -> Path | None:
        """The newest checkpoint folder (the one ``last`` names), or None before the first."""
        pointer = self.checkpoints / LAST
        return self.checkpoints / pointer.read_text().strip() if pointer.is_file() else None

    def candidates(self) -> list[Path]:
        """Checkpoint folders to resume from, best first: the one ``last`` names, then older steps."""
        latest = self.latest()
        steps = sorted((p for p in self.checkpoints.glob("step-*") if p.is_dir()), reverse=True)
        return ([latest] if latest is not None and latest.is_dir() else []) + [p for p in steps if p != latest]

    def finished(self, iterations: int) -> bool:
        return self.latest() == self.step_folder(iterations)

    def latest_model(self) -> Path | None:
        latest = self.latest()
        return None if latest is None else latest / MODEL_FILE

    def mark_latest(self, folder: Path) -> None:
        """Point ``last`` at ``folder`` and keep only the newest step folders."""
        atomic_write_text(self.checkpoints / LAST, folder.name + "\n")
        for old in sorted(self.checkpoints.glob("step-*"))[:-KEEP]:
            for file in old.iterdir():
                file.unlink()
            old.rmdir()
