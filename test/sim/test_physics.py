"""Randomised hidden physics and stop-and-restart motions: pushes whose outcome the camera cannot know."""

import dataclasses
import json

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from vidpred_ros.errors import InputError
from vidpred_ros.robot.motions import MOTIONS, add_stops, plan_motion
from vidpred_ros.sim.camera import CameraSetup
from vidpred_ros.sim.record import SceneJob, SimulationOptions, simulate, simulate_scene
from vidpred_ros.sim.scene import (
    PUSH_BOX,
    RANDOM_COM_FRACTION,
    RANDOM_FRICTION,
    RANDOM_MASS_KG,
    PushScene,
    SceneOptions,
)
from vidpred_ros.topics import Topics

RANDOM = SceneOptions(num_objects=4, camera=CameraSetup(width=64, height=48), physics="random")


def _job(draw: int, **fields) -> SceneJob:
    return SceneJob(seed=11, scene_index=0, first_push=0, pushes=1, options=RANDOM, physics_draw=draw, **fields)


@pytest.fixture(scope="module")
def draws():
    """One push played under three draws of hidden physics, and the first draw again."""
    return [simulate_scene(_job(draw))[0] for draw in (0, 1, 2, 0)]


def test_hidden_physics_is_drawn_in_its_ranges_for_every_object(draws) -> None:
    for record in draws:
        assert len(record.physics) == RANDOM.num_objects
        for physics in record.physics:
            assert RANDOM_MASS_KG[0] <= physics.mass_kg <= RANDOM_MASS_KG[1]
            assert RANDOM_FRICTION[0] <= physics.friction <= RANDOM_FRICTION[1]
            assert physics.com_offset_m[2] <= 0.0 and max(map(abs, physics.com_offset_m)) < 0.05
    assert draws[0].physics == draws[3].physics and draws[0].physics != draws[1].physics


def test_the_same_commands_under_other_physics_end_elsewhere(draws) -> None:
    commands = [np.array([f.command_position for f in r.frames]) for r in draws]
    ends = [r.frames[-1].object_positions for r in draws]
    for other in commands[1:]:
        np.testing.assert_array_equal(other, commands[0])  # the same motion, command for command
    np.testing.assert_array_equal(ends[3], ends[0])        # the same draw replays exactly
    assert max(np.linalg.norm(ends[d] - ends[0], axis=1).max() for d in (1, 2)) > 0.01


def test_a_rebuilt_object_keeps_its_place_and_looks_the_same() -> None:
    """With no centre-of-mass offset a rebuilt object lies exactly where it lay: only its physics changed."""
    scene = PushScene(3, RANDOM)
    try:
        before = scene.observe()
        scene._settle = lambda **_: None  # look before anything moves
        scene.draw_hidden_physics(np.random.default_rng(0), com_fraction=0.0)
        after = scene.observe()
        np.testing.assert_allclose(after.object_positions, before.object_positions, atol=1e-9)
        np.testing.assert_array_equal(after.image, before.image)
        masses = [scene.client.getDynamicsInfo(b, -1)[0] for b in scene.object_ids]
        assert all(RANDOM_MASS_KG[0] <= m <= RANDOM_MASS_KG[1] for m in masses)
    finally:
        scene.close()
    assert RANDOM_COM_FRACTION > 0


def test_the_physics_rides_in_the_start_events_only_when_random(tmp_path) -> None:
    for physics in ("scene", "random"):
        bag = tmp_path / physics
        simulate(bag, SimulationOptions(pushes=2, seed=2, image_size="48x48", num_objects=2, physics=physics),
                 progress=False)
        with AnyReader([bag]) as reader:
            connections = [c for c in reader.connections if c.topic == Topics().events]
            events = [json.loads(reader.deserialize(raw, c.msgtype).data)
                      for c, _, raw in reader.messages(connections=connections)]
        starts = [e for e in events if e["event"] == "start"]
        assert len(starts) == 2
        if physics == "scene":
            assert not any("physics" in e for e in events)
        else:
            assert all(len(e["physics"]) == 2 and set(e["physics"][0]) == {"mass_kg", "friction", "com_offset_m"}
                       for e in starts)
            assert starts[0]["physics"] != starts[1]["physics"]
    with pytest.raises(InputError, match="physics must be one of"):
        SimulationOptions(pushes=1, physics="chaotic")


@pytest.mark.parametrize("kind", MOTIONS)
def test_stops_hold_the_tool_for_5_to_20_frames_then_go_on(kind: str) -> None:
    for seed in range(10):
        plain = plan_motion(kind, np.random.default_rng(seed), PUSH_BOX)
        stopped = plan_motion(kind, np.random.default_rng(seed), PUSH_BOX, stops=True)
        assert len(plain) + 5 <= len(stopped) <= len(plain) + 60
        # The same points in the same order once the holds are taken out.
        moving = stopped[np.concatenate([[True], np.linalg.norm(np.diff(stopped, axis=0), axis=1) > 1e-12])]
        np.testing.assert_array_equal(moving, plain[np.concatenate(
            [[True], np.linalg.norm(np.diff(plain, axis=0), axis=1) > 1e-12])])
        held = np.linalg.norm(np.diff(stopped, axis=0), axis=1) < 1e-12
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], held.astype(int), [0]]))))[::2]
        contact = np.isclose(stopped[1:, 2], PUSH_BOX.push_height)
        assert held[contact].sum() >= 5 and runs.max() >= 5


def test_add_stops_inserts_holds_between_points() -> None:
    path = np.arange(10.0)[:, None] * np.ones((1, 3))
    stopped = add_stops(path, np.random.default_rng(0), max_stops=2, hold=(4, 4))
    assert len(stopped) in (14, 18)
    np.testing.assert_array_equal(np.unique(stopped, axis=0), path)


def test_stops_reach_the_recording_and_the_arm_holds_still() -> None:
    [record] = simulate_scene(dataclasses.replace(_job(0), stops=1.0))
    commands = np.array([f.command_position for f in record.frames])
    measured = np.array([f.tool_position for f in record.frames])
    still = np.linalg.norm(np.diff(commands, axis=0), axis=1) < 1e-12
    low = commands[1:, 2] < PUSH_BOX.push_height + 1e-6
    assert (still & low).sum() >= 5
    # Two frames after a held command starts, the tool stands (within 2 mm a step).
    steps = np.linalg.norm(np.diff(measured, axis=0), axis=1)
    holds = np.flatnonzero(still[:-3] & still[1:-2] & still[2:-1] & still[3:] & low[:-3])
    assert holds.size and np.all(steps[holds + 3] < 2e-3)


def test_a_push_task_draws_hidden_physics_of_its_own_seed() -> None:
    from vidpred_ros.sim.task import PushTaskOptions, first_usable_task

    options = PushTaskOptions(camera=CameraSetup(width=64, height=48), physics="random")
    tasks = [first_usable_task(0, options) for _ in range(2)]
    try:
        assert tasks[0].seed == tasks[1].seed and len(tasks[0].physics) == options.num_objects
        assert tasks[0].physics == tasks[1].physics  # a function of the seed
        np.testing.assert_array_equal(tasks[0].object_position(), tasks[1].object_position())
    finally:
        for task in tasks:
            task.scene.close()
