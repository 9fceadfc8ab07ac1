import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
from conftest import write_bag  # noqa: F401  (the bag factory of the data tests)

from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import convert_all


@pytest.fixture
def tiny_shards(write_bag, tmp_path: Path) -> Path:  # noqa: F811  (the imported fixture)
    """Shards of 16x16 frames: 8 pushes of 21 frames in two bags, objects 'seen'."""
    out = tmp_path / "shards"
    convert_all([write_bag(f"b{i}", pushes=4) for i in range(2)], out, ConversionOptions(image_size=16),
                progress=False)
    return out
