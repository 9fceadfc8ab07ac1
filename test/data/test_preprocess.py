import numpy as np
import pytest

from vidpred_ros.data.preprocess import center_crop_square, preprocess_image
from vidpred_ros.errors import InputError


def test_center_crop_of_a_5_to_4_frame_keeps_the_middle() -> None:
    image = np.zeros((512, 640, 3), dtype=np.uint8)
    image[:, 64:576] = 200
    crop = center_crop_square(image)
    assert crop.shape == (512, 512, 3) and np.all(crop == 200)


def test_downsampling_is_an_area_average() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(128, 160, 3), dtype=np.uint8)
    out = preprocess_image(image, 64)
    assert out.shape == (3, 64, 64) and out.dtype == np.float32
    crop = image[:, 16:144].astype(np.float64) / 255.0
    expected = crop.reshape(64, 2, 64, 2, 3).mean(axis=(1, 3)).transpose(2, 0, 1)
    np.testing.assert_allclose(out, expected, atol=1.0 / 255 + 1e-6)


def test_bad_image_is_named() -> None:
    with pytest.raises(InputError, match="uint8 RGB"):
        preprocess_image(np.zeros((4, 4), dtype=np.uint8), 2)
