"""The pushing task: camera projection, a clean set-up, ground truth that a push changes."""

import numpy as np
import pytest

from vidpred_ros.assets import CONFIG
from vidpred_ros.sim.camera import CameraSetup
from vidpred_ros.sim.scene import PUSH_HEIGHT
from vidpred_ros.sim.task import (
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    PushTask,
    PushTaskOptions,
    UnusableScene,
    first_usable_task,
)


def test_projection_matches_pybullets_own_matrices() -> None:
    import pybullet

    camera = CameraSetup()
    view = np.array(pybullet.computeViewMatrix(camera.eye, camera.target, [0, 0, 1])).reshape(4, 4).T
    projection = np.array(pybullet.computeProjectionMatrixFOV(camera.fov_deg, camera.width / camera.height,
                                                              camera.near, camera.far)).reshape(4, 4).T
    points = np.random.default_rng(0).uniform([0.3, -0.25, 0.0], [0.8, 0.25, 0.3], size=(20, 3))
    clip = (projection @ view @ np.c_[points, np.ones(20)].T).T
    ndc = clip[:, :2] / clip[:, 3:]
    # OpenGL's NDC spans the pixel edges; rows run downwards in the image.
    expected = np.c_[(ndc[:, 0] + 1) / 2 * camera.width - 0.5, (1 - ndc[:, 1]) / 2 * camera.height - 0.5]
    np.testing.assert_allclose(camera.project(points), expected, atol=1e-4)  # PyBullet's matrices are float32


@pytest.fixture(scope="module")
def task():
    task = PushTask(0)
    yield task
    task.close()


def test_task_starts_ready_behind_the_object(task: PushTask) -> None:
    assert 0.075 <= task.initial_distance <= 0.125
    frame = task.observe()
    assert abs(frame.tool_position[2] - PUSH_HEIGHT) < 0.015
    offset = task.goal[:2] - task.object_position()[:2]
    behind = task.object_position()[:2] - frame.tool_position[:2]
    assert np.dot(offset, behind) > 0  # the tool is on the far side of the object from the goal
    designated, goal = task.pixels()
    camera = task.options.camera
    for u, v in (designated[0], goal[0]):
        assert 0 <= u < camera.width and 0 <= v < camera.height
    assert frame.visible_pixels.get(task.target, 0) >= 20


def test_pushing_towards_the_goal_brings_the_object_closer(task: PushTask) -> None:
    direction = task.goal[:2] - task.object_position()[:2]
    direction /= np.linalg.norm(direction)
    for _ in range(12):
        task.step(task.command_position + np.r_[direction * 0.01, 0.0])
    assert task.distance_to_goal() < task.initial_distance - 0.02


def test_commands_are_held_inside_the_bin_above_push_height(task: PushTask) -> None:
    task.step(np.array([5.0, -5.0, -1.0]))
    np.testing.assert_allclose(task.command_position, [*WORKSPACE_HIGH[:1], WORKSPACE_LOW[1], PUSH_HEIGHT])


def test_the_shipped_visual_mpc_config_has_this_workspace() -> None:
    import yaml

    config = CONFIG / "visual_mpc.yaml"
    planner = yaml.safe_load(config.read_text())["planner"]["ros__parameters"]
    np.testing.assert_allclose(planner["workspace_low"], WORKSPACE_LOW)
    np.testing.assert_allclose(planner["workspace_high"], WORKSPACE_HIGH)


def test_the_same_seed_gives_the_same_task_and_bad_set_ups_are_refused() -> None:
    first, second = PushTask(2), PushTask(2)
    try:
        np.testing.assert_array_equal(first.goal, second.goal)
        assert first.target == second.target
    finally:
        first.close()
        second.close()
    with pytest.raises(UnusableScene, match="scene seed 1: coming down, the tool hit an object"):
        PushTask(1, PushTaskOptions())
    usable = first_usable_task(1)
    usable.close()
    assert usable.seed == 2
