import numpy as np
import pytest

from vidpred_ros.data.vectors import pose_to_vector, quaternion_to_matrix


def test_quaternion_matrix_is_a_rotation() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(10, 4))
    r = quaternion_to_matrix(q)
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0)


@pytest.mark.parametrize("quaternion,pitch,yaw", [
    ((0, 0, 0, 1), -np.pi / 2, 0.0),                  # identity: tool axis points up
    ((1, 0, 0, 0), np.pi / 2, 0.0),                   # roll pi: pointing down, x axis along +x
    ((0, 0, np.sin(0.3), np.cos(0.3)), -np.pi / 2, 0.6),  # turned 0.6 rad about the vertical
])
def test_pose_to_vector(quaternion, pitch, yaw) -> None:
    vector = pose_to_vector(np.array([1.0, 2.0, 3.0]), np.array(quaternion, dtype=float))
    assert vector.dtype == np.float32 and vector.shape == (5,)
    np.testing.assert_allclose(vector, [1, 2, 3, pitch, yaw], atol=1e-6)
