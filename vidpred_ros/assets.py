"""What the package ships, and the one function that finds it in every kind of install.

The shipped files live once, at the repository's top level::

    models/cdna_small.safetensors        the default model
    models/cdna_sv2p_small.safetensors   its stochastic counterpart (SV2P latent)
    bags/sample_{seen,novel}/            sample recordings (rosbag2, mcap)
    config/train/NAME.yaml               training runs (`vidpred train --config NAME`)
    config/robots/NAME.yaml              robot mappings (`--robot NAME`)
    config/*.yaml                        ROS parameter files
    msg/ srv/ CMakeLists.txt ...         the ROS interfaces and their build (`vidpred ros build`)

Three installs put them in three places: a source checkout (and an editable
install of it) has them beside the package; a wheel carries a copy inside the
package, ``vidpred_ros/share/`` (setup.py puts it there); colcon installs them to
``<prefix>/share/vidpred_ros/``. ``find_share`` looks in that order.
"""

from __future__ import annotations

import os
from pathlib import Path

from vidpred_ros.errors import InputError

PACKAGE = Path(__file__).parent


def find_share(package: Path = PACKAGE, ament_prefix_path: str | None = None) -> Path:
    """The folder holding package.xml, models/, config/ and bags/ for the package at ``package``.

    ``ament_prefix_path`` (default: the environment's) lists the colcon prefixes
    tried last, for a package found somewhere else than its own prefix.
    """
    if ament_prefix_path is None:
        ament_prefix_path = os.environ.get("AMENT_PREFIX_PATH", "")
    candidates = [package / "share",                                   # a wheel
                  package.resolve().parent,                            # a checkout (or a symlinked install)
                  package.parent.parent.parent.parent / "share" / "vidpred_ros"]  # <prefix>/lib/pythonX/site-packages
    candidates += [Path(prefix) / "share" / "vidpred_ros" for prefix in ament_prefix_path.split(os.pathsep) if prefix]
    for folder in candidates:
        if (folder / "package.xml").is_file() and (folder / "models").is_dir() and (folder / "config").is_dir():
            return folder
    raise InputError(f"the shipped files (models/, config/, bags/) of the package at {package} were not found; "
                     f"looked in {', '.join(map(str, candidates))}")


SHARE = find_share()
CONFIG = SHARE / "config"
DEFAULT_MODEL = SHARE / "models" / "cdna_small.safetensors"
STOCHASTIC_MODEL = SHARE / "models" / "cdna_sv2p_small.safetensors"


def sample_bag(name: str) -> Path:
    """A shipped sample recording: "seen" or "novel" objects."""
    path = SHARE / "bags" / f"sample_{name}"
    if not path.is_dir():
        raise InputError(f"no shipped sample bag {name!r}; choose from {shipped_names(SHARE / 'bags', 'sample_')}")
    return path


def model_path(path: str | Path | None) -> Path:
    """A checkpoint to load: a file as given, a shipped model by its name (``cdna_sv2p_small``), or the shipped
    default; InputError if it is not there."""
    if not path:
        return DEFAULT_MODEL
    checkpoint = Path(path)
    if checkpoint.suffix != ".safetensors" and checkpoint.parent == Path("."):
        checkpoint = SHARE / "models" / f"{checkpoint.name}.safetensors"
        if not checkpoint.is_file():
            raise InputError(f"no shipped model {str(path)!r}; give a .safetensors file or one of "
                             f"{shipped_names(SHARE / 'models')}")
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
