"""How the ROS tests start the package's executables (``vidpred_ros.ros.processes``), each test in a
ROS domain of its own."""

import os
import subprocess
import sys
from pathlib import Path

from vidpred_ros.ros.processes import ROS2, interrupt, node_command, start

__all__ = ["ROS2", "node_command", "process_environment", "start", "stop_cleanly"]


def process_environment(domain: int) -> dict[str, str]:
    """A ROS_DOMAIN_ID of the test's own, and this venv's python first on PATH (the installed scripts run
    `python3` from PATH, as for a user who activated the venv)."""
    return {**os.environ, "ROS_DOMAIN_ID": str(domain + os.getpid() % 30), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}


def stop_cleanly(process: subprocess.Popen) -> str:
    """SIGINT to its process group; it must exit 0 without a traceback. Its output."""
    interrupt(process)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 0 and "never retrieved" not in output and "Traceback" not in output, output[-3000:]
    return output
