"""Every ROS test runs beside busy processes, one per core: a robot computer is never quiet, and a test
that passes only on a quiet machine is a bug in the test or in the code. VIDPRED_TEST_HOGS=N sets how
many (0: none). The busy processes run for each module of this folder, and stop with it: the other
tests run as they are."""

import os

import pytest

from vidpred_ros.cpu_load import CPUHogs


@pytest.fixture(scope="module", autouse=True)
def busy_machine():
    count = os.environ.get("VIDPRED_TEST_HOGS")
    with CPUHogs(None if count is None else int(count)) as hogs:
        yield hogs
