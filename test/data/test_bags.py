from pathlib import Path

import numpy as np
import pytest

from vidpred_ros.data.bags import image_to_array, read_pushes
from vidpred_ros.errors import InputError
from vidpred_ros.sim.record import image_message

SAMPLE = Path(__file__).resolve().parents[2] / "bags" / "sample_seen"


def test_padded_rows_are_honoured() -> None:
    image = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    msg = image_message(image, 0, "cam")
    padded = np.zeros((4, 16), dtype=np.uint8)
    padded[:, :15] = image.reshape(4, 15)
    msg.step, msg.data = 16, padded.reshape(-1)
    assert np.array_equal(image_to_array(msg), image)
    msg.encoding = "yuv422"
    with pytest.raises(InputError, match="encoding 'yuv422'"):
        image_to_array(msg)


def test_read_pushes_of_the_sample_bag() -> None:
    pushes = read_pushes(SAMPLE)
    assert [p.index for p in pushes] == list(range(6))
    for push in pushes:
        assert 30 <= len(push.stamps_ns) <= 50 and np.all(np.diff(push.stamps_ns) == 100_000_000)
        assert push.images.shape[1:] == (128, 160, 3)
        assert push.states.shape == push.actions.shape == (len(push.stamps_ns), 5)
        # The measured pose follows the command: within a few centimetres after the approach.
        assert np.median(np.abs(push.states[-10:, :2] - push.actions[-10:, :2])) < 0.05


def test_missing_topic_is_named(tmp_path: Path) -> None:
    from vidpred_ros.sim.record import Topics
    with pytest.raises(InputError, match=r"lacks topic\(s\) \['/nope'\]"):
        read_pushes(SAMPLE, Topics(image="/nope"))
