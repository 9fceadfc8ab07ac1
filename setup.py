"""pip's build of vidpred_ros; colcon builds the same sources through CMakeLists.txt (docs/ros.md).

The metadata lives in pyproject.toml. What this file adds: a wheel carries the
repository's top-level shipped files (models/, config/, bags/) and what
`vidpred ros build` needs to build the ROS interfaces (msg/, srv/, cmake/,
scripts/, launch/, CMakeLists.txt, package.xml), copied into
``vidpred_ros/share/``: the layout a colcon install has in ``share/vidpred_ros/``,
so ``vidpred_ros.assets.find_share`` finds both the same way.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = ("models", "config", "bags", "msg", "srv", "cmake", "scripts", "launch", "CMakeLists.txt", "package.xml")


class BuildWithSharedFiles(build_py):
    def run(self) -> None:
        super().run()
        if self.editable_mode:  # an editable install reads them from the checkout
            return
        share = Path(self.build_lib) / "vidpred_ros" / "share"
        for name in SHIPPED:
            source = ROOT / name
            if source.is_dir():
                shutil.copytree(source, share / name, dirs_exist_ok=True,
                                ignore=shutil.ignore_patterns("__pycache__"))
            else:
                share.mkdir(parents=True, exist_ok=True)
                shutil.copy2(source, share / name)


setup(cmdclass={"build_py": BuildWithSharedFiles})
