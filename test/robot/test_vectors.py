import numpy as np
import pytest

from vidpred_ros.errors import InputError
from vidpred_ros.robot.vectors import pose_to_vector, quaternion_to_matrix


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


def test_counterfactuals_start_at_the_last_commanded_pose() -> None:
    from vidpred_ros.robot.vectors import counterfactual, counterfactual_origin

    # Context of 2 frames: the measured state lags the command by 2 cm and 0.03 rad of pitch.
    states = np.array([[0.48, 0.0, 0.1, 1.54, 0.0], [0.49, 0.0, 0.1, 1.54, 0.0], [0.50, 0, 0.1, 1.54, 0]])
    actions = np.array([[0.51, 0.0, 0.1, 1.57, 0.0], [0.52, 0.0, 0.1, 1.57, 0.0], [0.53, 0.0, 0.1, 1.57, 0.0]])
    origin = counterfactual_origin(states, actions, context_frames=2)
    np.testing.assert_array_equal(origin, actions[0])          # the command that led to the last context frame
    recorded = actions[1:]
    np.testing.assert_array_equal(counterfactual("zero", recorded, origin), [actions[0], actions[0]])
    np.testing.assert_allclose(counterfactual("scale:1.5", recorded, origin)[:, 0], [0.525, 0.54])
    np.testing.assert_allclose(counterfactual("scale:1.5", recorded, origin)[:, 3], 1.57)  # pitch held: no jump
    assert counterfactual("recorded", recorded, origin) is recorded
    batch = counterfactual("zero", np.stack([recorded] * 4), np.stack([origin] * 4))
    assert batch.shape == (4, 2, 5)
    np.testing.assert_array_equal(counterfactual_origin(states, actions, context_frames=1), states[0])
    with pytest.raises(InputError, match="unknown action set 'reverse'"):
        counterfactual("reverse", recorded, origin)


def test_poses_that_arrive_one_by_one_are_refused_naming_the_pose_and_the_value() -> None:
    from types import SimpleNamespace

    from vidpred_ros.robot.vectors import checked_pose_vectors, pose_message_to_vector
    down = np.array([1.0, 0.0, 0.0, 0.0])  # half a turn about x: the tool pointing down, pitch +pi/2
    vector = checked_pose_vectors(np.zeros((2, 3)), np.stack([down, down]), "context_poses")
    np.testing.assert_allclose(vector[:, 3], np.pi / 2, atol=1e-6)
    for quaternion, norm in (([1e300, 0.0, 0.0, 0.0], "inf"), ([0.0, 0.0, 0.0, 0.0], "0"),
                             ([0.75, 0.0, 0.0, 0.75], "1.06066")):
        with pytest.raises(InputError, match=rf"context_poses\[1\]\.orientation = .* \(x, y, z, w\) is not a unit "
                                             rf"quaternion: norm {norm}, must be 1 within 1%"):
            checked_pose_vectors(np.zeros((2, 3)), np.stack([down, quaternion]), "context_poses")
    with pytest.raises(InputError, match=r"context_poses\[0\]\.position = \[nan, 0.0, 0.0\]: every value must be"):
        checked_pose_vectors(np.array([[np.nan, 0, 0], [0, 0, 0]]), np.stack([down, down]), "context_poses")
    message = SimpleNamespace(pose=SimpleNamespace(position=SimpleNamespace(x=0.0, y=0.0, z=0.0),
                                                   orientation=SimpleNamespace(x=1e300, y=0.0, z=0.0, w=0.0)))
    with pytest.raises(InputError, match=r"^the gripper pose\.orientation = \[1e\+300"):
        pose_message_to_vector(message, "the gripper pose")
