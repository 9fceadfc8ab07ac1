"""Busy processes beside a measurement: a robot computer is never quiet.

Drivers, perception and logging share the robot's cores with the predictor, so
the benchmarks and tests that claim something about a loaded machine start
their own load: ``CPUHogs(n)`` runs ``n`` processes that spin in a pure-Python
loop (one per core keeps every core busy) until stopped.
"""

from __future__ import annotations

import subprocess
import sys

from vidpred_ros.resources import cores

SPIN = "while True: pass"


class CPUHogs:
    """``count`` busy-loop processes while started; a context manager, also started and stopped by hand."""

    def __init__(self, count: int | None = None):
        self.count = cores() if count is None else count
        self.processes: list[subprocess.Popen] = []

    @property
    def running(self) -> bool:
        return bool(self.processes)

    def start(self) -> "CPUHogs":
        if not self.processes:
            self.processes = [subprocess.Popen([sys.executable, "-c", SPIN], stdin=subprocess.DEVNULL,
                                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                              for _ in range(self.count)]
        return self

    def stop(self) -> None:
        for process in self.processes:
            process.kill()
        for process in self.processes:
            process.wait()
        self.processes = []

    def __enter__(self) -> "CPUHogs":
        return self.start()

    def __exit__(self, *_) -> None:
        self.stop()
