"""How the ROS tests start the package's executables: as a user would, with `ros2 run` where the ROS CLI
is installed, else with `vidpred ros run` (Jazzy from pip)."""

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


def process_environment(domain: int) -> dict[str, str]:
    """A ROS_DOMAIN_ID of the test's own, and this venv's python first on PATH (the installed scripts run
    `python3` from PATH, as for a user who activated the venv)."""
    return {**os.environ, "ROS_DOMAIN_ID": str(domain + os.getpid() % 30), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}


def start(command: list[str], env: dict[str, str]) -> subprocess.Popen:
    """In a session of its own, so that SIGINT reaches the node under `ros2 run` too."""
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def stop_cleanly(process: subprocess.Popen) -> str:
    """SIGINT to its process group; it must exit 0 without a traceback. Its output."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 0 and "never retrieved" not in output and "Traceback" not in output, output[-3000:]
    return output
