import numpy as np
import pytest

from vidpred_ros.errors import InputError
from vidpred_ros.robot.preprocess import center_crop_square, crop_and_resize, to_model_input


def test_center_crop_of_a_5_to_4_frame_keeps_the_middle() -> None:
    image = np.zeros((512, 640, 3), dtype=np.uint8)
    image[:, 64:576] = 200
    crop = center_crop_square(image)
    assert crop.shape == (512, 512, 3) and np.all(crop == 200)


def test_downsampling_is_an_area_average() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(128, 160, 3), dtype=np.uint8)
    out = to_model_input(crop_and_resize(image, 64))
    assert out.shape == (3, 64, 64) and out.dtype == np.float32
    crop = image[:, 16:144].astype(np.float64) / 255.0
    expected = crop.reshape(64, 2, 64, 2, 3).mean(axis=(1, 3)).transpose(2, 0, 1)
    np.testing.assert_allclose(out, expected, atol=1.0 / 255 + 1e-6)


def test_bad_image_is_named() -> None:
    with pytest.raises(InputError, match="uint8 RGB"):
        crop_and_resize(np.zeros((4, 4), dtype=np.uint8), 2)


def test_camera_pixels_map_to_where_the_resized_image_puts_them() -> None:
    from vidpred_ros.robot.preprocess import camera_to_model_pixels, model_to_camera_pixels

    image = np.zeros((128, 160, 3), dtype=np.uint8)
    image[20:22, 40:42] = 255  # a 2x2 block centred on camera pixel (u, v) = (40.5, 20.5)
    small = crop_and_resize(image, 64)[..., 0].astype(float)
    v, u = np.nonzero(small)
    centre = [np.average(u, weights=small[v, u]), np.average(v, weights=small[v, u])]
    np.testing.assert_allclose(camera_to_model_pixels(np.array([40.5, 20.5]), 160, 128, 64), centre)
    points = np.random.default_rng(0).uniform(0, 120, size=(5, 2))
    np.testing.assert_allclose(model_to_camera_pixels(camera_to_model_pixels(points, 160, 128, 64), 160, 128, 64),
                               points)


def _area_weights(n: int, size: int) -> np.ndarray:
    """(size, n): the share of input pixel j that output pixel i covers, divided by the pixels per output."""
    edges = np.arange(size + 1) * n / size
    return np.array([[max(0.0, min(edges[i + 1], j + 1) - max(edges[i], j)) for j in range(n)]
                     for i in range(size)]) * size / n


def test_downsampling_at_a_non_integer_factor_is_the_exact_area_average() -> None:
    from vidpred_ros.robot.preprocess import crop_and_resize

    image = np.random.default_rng(1).integers(0, 256, size=(120, 150, 3), dtype=np.uint8)  # 120 -> 16: 7.5 each
    weights = _area_weights(120, 16)
    expected = np.einsum("iy,yxc,jx->ijc", weights, image[:, 15:135].astype(float), weights)
    assert np.abs(crop_and_resize(image, 16) - expected).max() <= 0.5 + 1e-6


@pytest.mark.parametrize("layout", ["blue first", "one channel", "padded rows", "alpha"])
def test_views_resize_exactly_like_their_copies(layout: str) -> None:
    from vidpred_ros.robot.preprocess import crop_and_resize

    stored = np.random.default_rng(2).integers(0, 256, size=(96, 130, 4), dtype=np.uint8)
    view = {"blue first": stored[:, :, 2::-1], "one channel": np.broadcast_to(stored[:, :, :1], (96, 130, 3)),
            "padded rows": np.ascontiguousarray(stored[:, :, :3])[:, :120], "alpha": stored[:, :, :3]}[layout]
    out = crop_and_resize(view, 24)
    assert out.flags.c_contiguous and np.array_equal(out, crop_and_resize(np.ascontiguousarray(view), 24))


def test_unit_to_uint8_rounds_and_clips_alike_for_numpy_and_torch() -> None:
    import torch

    from vidpred_ros.robot.preprocess import unit_to_uint8
    values = np.array([-0.5, 0.0, 0.6 / 255, 0.4 / 255, 0.5, 1.0, 2.0], dtype=np.float32)
    expected = [0, 0, 1, 0, 128, 255, 255]
    assert unit_to_uint8(values).tolist() == expected and unit_to_uint8(values).dtype == np.uint8
    assert unit_to_uint8(torch.from_numpy(values)).tolist() == expected
    assert unit_to_uint8(torch.from_numpy(values)).dtype == torch.uint8
    levels = np.arange(256, dtype=np.uint8).reshape(16, 16, 1).repeat(3, axis=-1)
    assert np.array_equal(unit_to_uint8(to_model_input(levels)), levels.transpose(2, 0, 1))  # a lossless round trip
