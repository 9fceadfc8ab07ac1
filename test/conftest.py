# isort: off
import vidpred_ros  # noqa: F401  (first: it makes OpenMP wait passively before torch loads, as every process of ours)
# isort: on
import pytest
import torch


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)
