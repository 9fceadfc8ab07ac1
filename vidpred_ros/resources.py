"""How this package's processes use a machine they share with the rest of a robot computer.

PyTorch's intra-op threads are OpenMP threads. Between parallel regions GNU
OpenMP keeps them spinning for a while before they sleep; on a machine whose
cores are busy with other work (drivers, perception, the simulator, a second
rollout) a spinning thread takes a core from the thread that would make
progress, and a rollout ran 3-10x slower than its fair share
(docs/benchmarks.md, "Under load"). Passive waiting (``OMP_WAIT_POLICY=PASSIVE``)
costs a few per cent on a quiet machine and keeps the slowdown at the share of
the cores the process really gets. OpenMP reads the policy once, when PyTorch
loads it, so importing ``vidpred_ros`` sets it: the ``vidpred`` command, the ROS
executables, the tests and a user's own script that imports the package before
torch all wait passively; a user's own setting is kept.
"""

from __future__ import annotations

import ctypes
import os

WAIT_POLICY = "OMP_WAIT_POLICY"


def cores() -> int:
    """The cores this process may run on (its affinity, not the machine's count)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def wait_passively() -> str:
    """Make OpenMP threads sleep when idle, unless the environment already says how; the policy in force.
    Only effective before torch is imported."""
    return os.environ.setdefault(WAIT_POLICY, "PASSIVE")


def retain_freed_memory() -> bool:
    """Ask glibc to keep freed heap memory for the next rollout (process-wide; False where there is no glibc).

    Every step of a rollout frees and reallocates the same tens of MB. By default
    glibc hands much of it back to the kernel and page-faults it in again; with
    the trim threshold at 1 GiB and the mmap threshold at its 32 MiB maximum the
    rollouts keep their memory (docs/benchmarks.md). What is kept is bounded by
    the rollout's own peak.
    """
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
    return mallopt is not None and bool(mallopt(m_trim_threshold, 1 << 30)) and bool(
        mallopt(m_mmap_threshold, 32 << 20))
