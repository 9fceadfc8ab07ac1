"""OpenMP's idle threads sleep in every process that imports the package before PyTorch."""

import os
import subprocess
import sys

import pytest

from vidpred_ros.resources import WAIT_POLICY

SHOW = f"import os, sys, vidpred_ros; print(os.environ['{WAIT_POLICY}'], 'torch' in sys.modules)"


@pytest.mark.parametrize(("given", "in_force"), [(None, "PASSIVE"), ("ACTIVE", "ACTIVE")])
def test_importing_the_package_waits_passively_unless_told_otherwise(given: str | None, in_force: str) -> None:
    env = {k: v for k, v in os.environ.items() if k != WAIT_POLICY}
    if given is not None:
        env[WAIT_POLICY] = given
    shown = subprocess.run([sys.executable, "-c", SHOW], env=env, capture_output=True, text=True, check=True)
    assert shown.stdout.split() == [in_force, "False"]  # set before anything loads torch
