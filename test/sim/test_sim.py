"""The simulated pushes: physics, occlusion, object sets, determinism, and the recorded bag."""

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from vidpred_ros.assets import sample_bag
from vidpred_ros.data.bags import ConversionOptions, read_episodes
from vidpred_ros.errors import InputError
from vidpred_ros.robot.motions import MOTIONS, plan_motion
from vidpred_ros.robot.vectors import pose_to_vector
from vidpred_ros.sim.camera import CameraSetup
from vidpred_ros.sim.record import SceneJob, SimulationOptions, simulate, simulate_scene
from vidpred_ros.sim.scene import OBJECT_SETS, PUSH_BOX, SceneOptions, draw_objects, mesh_is_finite
from vidpred_ros.topics import Topics

SMALL = SceneOptions(num_objects=5, camera=CameraSetup(width=80, height=64))


@pytest.fixture(scope="module")
def records():
    return simulate_scene(SceneJob(seed=3, scene_index=0, first_push=0, pushes=3, options=SMALL))


def test_object_sets_are_disjoint_and_large() -> None:
    seen, novel = set(OBJECT_SETS["seen"]), set(OBJECT_SETS["novel"])
    assert not seen & novel and len(seen) >= 100 and len(novel) >= 100


def test_the_one_broken_mesh_is_found() -> None:
    broken = [i for name in OBJECT_SETS for i in OBJECT_SETS[name] if not mesh_is_finite(i)]
    assert broken == [168]  # pybullet_data's random_urdfs/168.obj: every vertex NaN


def test_a_broken_mesh_drawn_is_replaced_and_other_draws_are_unchanged() -> None:
    seeds = {seed: np.random.default_rng(seed).choice(OBJECT_SETS["seen"], size=6, replace=False).tolist()
             for seed in range(2000)}
    hit = next(seed for seed, plain in seeds.items() if 168 in plain)
    drawn = draw_objects(np.random.default_rng(hit), "seen", 6)
    assert 168 not in drawn and len(set(drawn)) == 6 and set(drawn) <= set(OBJECT_SETS["seen"])
    assert [d for d, p in zip(drawn, seeds[hit], strict=True) if p != 168] == [p for p in seeds[hit] if p != 168]
    for seed in [s for s, plain in seeds.items() if 168 not in plain][:50]:
        assert draw_objects(np.random.default_rng(seed), "seen", 6) == seeds[seed]


def test_motions_last_3_to_5_seconds_at_10hz(records) -> None:
    assert {r.motion for r in records} <= {"push", "sweep"}
    for record in records:
        times = np.array([f.time_s for f in record.frames])
        assert 30 <= len(times) <= 50
        np.testing.assert_allclose(np.diff(times), 0.1, atol=1e-9)
        assert times[0] - record.still.time_s >= 0.3 - 1e-9  # the still comes before the arm moves


def _longest_hold(positions: np.ndarray, below: float) -> int:
    """Most consecutive steps that each move less than ``below`` metres."""
    longest = run = 0
    for still in np.linalg.norm(np.diff(positions, axis=0), axis=1) < below:
        run = run + 1 if still else 0
        longest = max(longest, run)
    return longest


@pytest.mark.parametrize("kind", MOTIONS)
def test_a_pace_change_holds_still_and_changes_speed_on_the_same_path(kind: str) -> None:
    for seed in range(20):
        plain = plan_motion(kind, np.random.default_rng(seed), PUSH_BOX)
        paced = plan_motion(kind, np.random.default_rng(seed), PUSH_BOX, pace_change=True)
        assert paced.shape == plain.shape
        np.testing.assert_allclose(paced[[0, -1]], plain[[0, -1]], atol=1e-12)  # same start, same end
        assert 3 <= _longest_hold(paced, 1e-9) <= 8 and _longest_hold(plain, 1e-9) == 0
        # Every paced point lies on the plain path's polyline (here: within 0.1 mm of its points or segments).
        contact = np.isclose(plain[:, 2], plain[:, 2].min())
        segments = plain[contact]
        for point in paced[np.isclose(paced[:, 2], plain[:, 2].min())]:
            d = point - segments[:-1]
            edge = segments[1:] - segments[:-1]
            t = np.clip(np.sum(d * edge, axis=1) / np.maximum(np.sum(edge * edge, axis=1), 1e-18), 0, 1)
            assert np.min(np.linalg.norm(d - t[:, None] * edge, axis=1)) < 1e-4
        if kind == "push":  # evenly spaced before: now two speeds, one on each side of the hold
            speeds = np.linalg.norm(np.diff(paced[contact], axis=0), axis=1)
            moving = speeds[speeds > 1e-9]
            assert 1.5 - 1e-9 <= moving.max() / moving.min() <= 2.0 + 1e-9


def test_pace_changes_reach_the_recorded_commands_and_the_arm_follows() -> None:
    paced = simulate_scene(SceneJob(seed=3, scene_index=0, first_push=0, pushes=2, options=SMALL, pace_changes=1.0))
    for record in paced:
        commands = np.array([f.command_position for f in record.frames])
        measured = np.array([f.tool_position for f in record.frames])
        assert _longest_hold(commands, 1e-9) >= 3
        assert _longest_hold(measured, 2e-3) >= 2  # the tool settles while the command holds
    with pytest.raises(InputError, match="pace_changes"):
        SimulationOptions(pushes=1, pace_changes=1.5)


@pytest.mark.parametrize("kind", MOTIONS)
def test_a_hover_wait_holds_the_hover_point_then_runs_the_same_motion(kind: str) -> None:
    for wait in (1, 4, 10):
        plain = plan_motion(kind, np.random.default_rng(wait), PUSH_BOX)
        waiting = plan_motion(kind, np.random.default_rng(wait), PUSH_BOX, hover_wait=wait)
        assert len(waiting) == len(plain) + wait
        np.testing.assert_array_equal(waiting[:wait + 1], np.repeat(plain[:1], wait + 1, axis=0))
        np.testing.assert_array_equal(waiting[wait:], plain)


def test_hover_waits_keep_the_arm_still_before_the_descent() -> None:
    job = SceneJob(seed=3, scene_index=0, first_push=0, pushes=3, options=SMALL, hover_waits=1.0)
    for record in simulate_scene(job):
        commands = np.array([f.command_position for f in record.frames])
        measured = np.array([f.tool_position for f in record.frames])
        held = np.flatnonzero(np.linalg.norm(commands - commands[0], axis=1) > 1e-9)[0]  # frames at the hover point
        assert 2 <= held <= 11 and 30 + held - 1 <= len(record.frames) <= 50 + held - 1
        # The arm stays where it is while the command holds, and moves once it descends.
        assert np.linalg.norm(measured[:held] - measured[0], axis=1).max() < 2e-3
        assert np.linalg.norm(measured[held + 2] - measured[0]) > 5e-3
    with pytest.raises(InputError, match="hover_waits"):
        SimulationOptions(pushes=1, hover_waits=-0.1)


def _path_distance(record, position: np.ndarray) -> float:
    path = np.array([f.tool_position[:2] for f in record.frames])
    return float(np.min(np.linalg.norm(path - position[:2], axis=1)))


def test_pushed_objects_move_and_untouched_ones_stay(records) -> None:
    moved, stayed = 0, 0
    for record in records:
        before, after = record.frames[0].object_positions, record.frames[-1].object_positions
        shifts = np.linalg.norm(after[:, :2] - before[:, :2], axis=1)
        near_path = np.array([_path_distance(record, p) < 0.18 for p in before])
        moved += int(np.sum(near_path & (shifts > 0.02)))
        for i in np.flatnonzero(~near_path):
            # Far from the tool and from everything that moved (objects push each other too).
            others = [j for j in range(len(before)) if j != i and shifts[j] > 0.005]
            if all(np.linalg.norm(before[j, :2] - before[i, :2]) > 0.15 for j in others):
                assert shifts[i] < 0.005
                stayed += 1
    assert moved >= 1 and stayed >= 1


def test_arm_leaves_view_between_motions_and_occludes_during_them(records) -> None:
    occluded = False
    for record in records:
        arm = 2  # body ids in load order: plane 0, tray 1, arm 2, then the objects
        still = record.still.visible_pixels
        moving = [f.visible_pixels.get(arm, 0) for f in record.frames]
        # Only the fixed pedestal (a few rows at the top edge) stays in view when retracted.
        assert still.get(arm, 0) < 0.05 * 80 * 64 * 0.5
        assert max(moving) > 4 * still.get(arm, 0)
        for frame in record.frames:
            for body in still:
                if body <= arm:
                    continue
                index = body - arm - 1
                moved = frame.object_positions[index] - record.frames[0].object_positions[index]
                unmoved = np.linalg.norm(moved) < 0.003
                if unmoved and frame.visible_pixels.get(body, 0) < 0.5 * still[body] and still[body] > 20:
                    occluded = True
    assert occluded


def test_same_seed_same_pushes_and_other_seed_differs() -> None:
    job = SceneJob(seed=5, scene_index=0, first_push=0, pushes=1, options=SMALL)
    a, b = simulate_scene(job), simulate_scene(job)
    assert np.array_equal(a[0].frames[-1].image, b[0].frames[-1].image)
    c = simulate_scene(SceneJob(seed=6, scene_index=0, first_push=0, pushes=1, options=SMALL))
    assert not np.array_equal(a[0].still.image, c[0].still.image)


def _read(bag: Path) -> dict[str, list]:
    messages: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for connection, timestamp, raw in reader.messages():
            messages.setdefault(connection.topic, []).append(
                (connection.msgtype, timestamp, reader.deserialize(raw, connection.msgtype)))
    return messages


@pytest.mark.parametrize("storage,compress", [("mcap", False), ("sqlite3", True)])
def test_bag_has_documented_topics_types_rates_and_counts(tmp_path: Path, storage: str, compress: bool) -> None:
    bag = tmp_path / "pushes"
    summary = simulate(bag, SimulationOptions(pushes=2, objects="novel", seed=1, storage=storage, image_size="80x64",
                                              num_objects=4, pushes_per_scene=1, compress=compress), progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pushes"]  # no staging folder left
    assert (bag / f"pushes.{'mcap' if storage == 'mcap' else 'db3'}").is_file()
    assert (bag / "metadata.yaml").read_text().count("version: 9") == 1
    messages = _read(bag)
    t = Topics()
    types = {topic: {m[0] for m in msgs} for topic, msgs in messages.items()}
    assert types == {t.image: {"sensor_msgs/msg/Image"}, t.camera_info: {"sensor_msgs/msg/CameraInfo"},
                     t.pose: {"geometry_msgs/msg/PoseStamped"}, t.command: {"geometry_msgs/msg/PoseStamped"},
                     t.events: {"std_msgs/msg/String"}}
    images = messages[t.image]
    assert len(images) == summary["frames"] == len(messages[t.pose]) == len(messages[t.camera_info])
    first = images[0][2]
    assert (first.width, first.height, first.encoding, first.step) == (80, 64, "rgb8", 240)
    assert first.header.frame_id == "camera_optical_frame"
    for _, timestamp, msg in images:  # header stamps are the bag's receive times
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == timestamp
    events = [json.loads(m[2].data) for m in messages[t.events]]
    assert [e["event"] for e in events] == ["still", "start", "end"] * 2
    assert {e["objects"] for e in events} == {"novel"} and [e["push"] for e in events[::3]] == [0, 1]
    # Within a motion the camera and the commanded pose run at 10 Hz.
    start = [m[1] for m in messages[t.events] if json.loads(m[2].data)["event"] == "start"][0]
    end = [m[1] for m in messages[t.events] if json.loads(m[2].data)["event"] == "end"][0]
    stamps = np.array([ts for _, ts, _ in images if start <= ts <= end])
    assert 30 <= len(stamps) <= 50 and np.all(np.diff(stamps) == 100_000_000)
    commands = [m for m in messages[t.command] if start <= m[1] <= end]
    assert len(commands) == len(stamps)
    pose = messages[t.pose][-1][2].pose
    vector = pose_to_vector([pose.position.x, pose.position.y, pose.position.z],
                            [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w])
    assert vector[3] == pytest.approx(np.pi / 2, abs=0.1) and abs(vector[4]) < 0.2  # tool points down
    if storage == "mcap":  # chunks carry CRCs, so a flipped bit is an error, not different data
        from mcap.records import Chunk
        from mcap.stream_reader import StreamReader

        path = bag / "pushes.mcap"
        with open(path, "rb") as handle:
            chunks = [r for r in StreamReader(handle, emit_chunks=True).records if isinstance(r, Chunk)]
        assert chunks and all(c.uncompressed_crc != 0 for c in chunks)
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0x01
        path.write_bytes(bytes(data))
        with pytest.raises(InputError, match="cannot be read .*([Cc]hecksum|CRC|corrupt)"):
            read_episodes(bag, ConversionOptions(image_size=16))


def test_bag_is_the_same_with_one_or_two_workers(tmp_path: Path) -> None:
    runs = []
    for workers in (1, 2):
        bag = tmp_path / f"w{workers}"
        simulate(bag, SimulationOptions(pushes=2, seed=4, workers=workers, image_size="48x48", num_objects=3,
                                        pushes_per_scene=1), progress=False)
        runs.append(_read(bag))
    for topic in runs[0]:
        assert [m[1] for m in runs[0][topic]] == [m[1] for m in runs[1][topic]]
    images = zip(runs[0][Topics().image], runs[1][Topics().image], strict=True)
    assert all(np.array_equal(a[2].data, b[2].data) for a, b in images)


def test_bad_arguments_are_named(tmp_path: Path) -> None:
    (tmp_path / "exists").mkdir()
    with pytest.raises(InputError, match="already exists"):
        simulate(tmp_path / "exists", SimulationOptions(pushes=1), progress=False)
    with pytest.raises(InputError, match="objects must be one of"):
        SimulationOptions(pushes=1, objects="other")
    with pytest.raises(InputError, match="storage must be one of"):
        SimulationOptions(pushes=1, storage="rosbag1")
    with pytest.raises(InputError, match="image_size must look like WIDTHxHEIGHT"):
        SimulationOptions(pushes=1, image_size="640")


@pytest.mark.parametrize("name,objects,pushes", [("sample_seen", "seen", 6), ("sample_novel", "novel", 4)])
def test_shipped_sample_bags(name: str, objects: str, pushes: int) -> None:
    bag = sample_bag(objects)
    messages = _read(bag)
    events = [json.loads(m[2].data) for m in messages[Topics().events]]
    assert [e["push"] for e in events if e["event"] == "start"] == list(range(pushes))
    assert {e["objects"] for e in events} == {objects}
    image = messages[Topics().image][0][2]
    assert (image.width, image.height) == (160, 128)
