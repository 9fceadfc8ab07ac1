"""What the package ships, and the one place that knows where it lies.

The files live inside the Python package, so an editable checkout, a wheel and
a colcon install (which copies the package whole) all find them the same way:

```
assets/models/cdna_small.safetensors   the default model
assets/bags/sample_{seen,novel}/       sample recordings (rosbag2, mcap)
assets/config/train/NAME.yaml          training runs (`vidpred train --config NAME`)
assets/config/robots/NAME.yaml         robot mappings (`--robot NAME`)
assets/config/*.yaml                   ROS parameter files (colcon installs them to share/vidpred_ros/config)
```
"""

from __future__ import annotations

from pathlib import Path

from vidpred_ros.errors import InputError

ROOT = Path(__file__).resolve().parent
CONFIG = ROOT / "config"
DEFAULT_MODEL = ROOT / "models" / "cdna_small.safetensors"


def sample_bag(name: str) -> Path:
    """A shipped sample recording: "seen" or "novel" objects."""
    path = ROOT / "bags" / f"sample_{name}"
    if not path.is_dir():
        raise InputError(f"no shipped sample bag {name!r}; choose from {shipped_names(ROOT / 'bags', 'sample_')}")
    return path


def model_path(path: str | Path | None) -> Path:
    """A checkpoint to load: the one given, or the shipped default; InputError if it is not there."""
    checkpoint = Path(path) if path else DEFAULT_MODEL
    if not checkpoint.is_file():
        raise InputError(f"model {checkpoint} does not exist (the shipped default is {DEFAULT_MODEL})")
    return checkpoint


def config_file(kind: str, name_or_path: str | Path) -> Path:
    """A YAML file of ``kind`` ("train" or "robots"): a path as given, or the name of a shipped one."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.parent != Path("."):
        if not path.is_file():
            raise InputError(f"{kind} config {path} does not exist")
        return path
    shipped = CONFIG / kind / f"{path.name}.yaml"
    if not shipped.is_file():
        raise InputError(f"no shipped {kind} config {str(name_or_path)!r}; give a YAML file or one of "
                         f"{shipped_names(CONFIG / kind)}")
    return shipped


def shipped_names(folder: Path, prefix: str = "") -> list[str]:
    return sorted(p.stem.removeprefix(prefix) if p.is_file() else p.name.removeprefix(prefix)
                  for p in folder.iterdir() if p.name.startswith(prefix) and p.name != "README.md")
