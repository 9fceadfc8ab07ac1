"""The package's executables as processes, started as a user starts them: `ros2 run` where the ROS CLI is
installed, else `vidpred ros run` (Jazzy from pip); and stopped as `ros2 launch` stops them (SIGINT)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

ROS2 = shutil.which("ros2")
VIDPRED = Path(sys.executable).parent / "vidpred"


def node_command(executable: str) -> list[str]:
    return [ROS2, "run", "vidpred_ros", executable] if ROS2 else [str(VIDPRED), "ros", "run", executable]


def start(command: list[str], env: dict[str, str] | None = None, output=subprocess.PIPE) -> subprocess.Popen:
    """As the leader of a new process group (``start_new_session``), so that SIGINT sent to the group reaches
    the node under `ros2 run` too (which does not pass a signal of its own on)."""
    return subprocess.Popen(command, env=env, stdout=output, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def interrupt(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
