"""The collector's motion and its bags, without ROS: inside the box, under the speed limit, held when paused,
numbered on after a restart, nothing left by an abandoned push."""

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from vidpred_ros.bagfile import TYPESTORE
from vidpred_ros.collect.collector import (
    CollectorOptions,
    EpisodeRecorder,
    PushCollector,
    push_motion,
    recorded_topics,
)
from vidpred_ros.errors import InputError
from vidpred_ros.robot.mapping import RobotMapping
from vidpred_ros.robot.motions import limit_speed

BOX = {"workspace_low": (0.3, -0.25, 0.075), "workspace_high": (0.8, 0.25, 0.25), "max_speed": 0.2}


def follow(collector: PushCollector, start: np.ndarray, steps: int, lag: float = 1.0):
    """Run the collector against an arm that moves ``lag`` of the way to each target per period."""
    tool, targets, events = np.asarray(start, float), [], []
    for _ in range(steps):
        step = collector.step(tool)
        targets.append(step.target)
        if step.event:
            events.append((len(targets) - 1, step.event, step.episode))
        tool = tool + lag * (step.target - tool)
    return np.array(targets), events


def test_options_have_no_default_box_or_speed_and_check_the_corners() -> None:
    with pytest.raises(TypeError):
        CollectorOptions()
    with pytest.raises(InputError, match="workspace_low .* must be below workspace_high"):
        CollectorOptions(**{**BOX, "workspace_high": (0.8, 0.25, 0.05)})
    with pytest.raises(InputError, match="max_speed"):
        CollectorOptions(**{**BOX, "max_speed": 0.0})


def test_pushes_stay_in_the_box_under_the_speed_limit_and_are_marked() -> None:
    options = CollectorOptions(**BOX, episodes=4, seed=3)
    collector = PushCollector(options, first_episode=0)
    targets, events = follow(collector, np.array([0.9, 0.3, 0.02]), 2000, lag=0.6)  # starts outside the box
    assert collector.finished and collector.done == 4
    assert (targets >= np.array(BOX["workspace_low"]) - 1e-9).all()
    assert (targets <= np.array(BOX["workspace_high"]) + 1e-9).all()
    steps = np.linalg.norm(np.diff(targets, axis=0), axis=1)
    assert steps.max() <= options.max_step + 1e-9
    assert [(e, n) for _, e, n in events] == [("start", 0), ("end", 0), ("start", 1), ("end", 1), ("start", 2),
                                              ("end", 2), ("start", 3), ("end", 3)]
    # Each recorded push is the planned motion, point for point, from its hover point on.
    for (start, _, n), (end, _, _) in zip(events[::2], events[1::2], strict=True):
        _, planned = push_motion(options, n)
        np.testing.assert_allclose(targets[start:end + 1], np.concatenate([planned, planned[-1:]]))
        assert planned[:, 2].min() == pytest.approx(0.075) and planned[0, 2] == pytest.approx(0.25)
    # Done: the arm is held where the last push ended.
    assert np.allclose(targets[-50:], targets[-1])


def test_the_motion_of_an_episode_depends_on_seed_and_episode_only() -> None:
    options = CollectorOptions(**BOX, seed=5)
    assert np.array_equal(push_motion(options, 7)[1], push_motion(options, 7)[1])
    assert not np.array_equal(push_motion(options, 7)[1], push_motion(options, 8)[1])
    # The speed limit slows a motion down and keeps its points in order.
    slow = push_motion(CollectorOptions(**{**BOX, "max_speed": 0.05}, seed=5), 7)[1]
    fast = push_motion(options, 7)[1]
    assert len(slow) > len(fast) and np.allclose(slow[-1], fast[-1])


def test_limit_speed_splits_long_steps_evenly_and_keeps_short_ones() -> None:
    path = limit_speed(np.zeros(3), np.array([[0.1, 0, 0], [0.1, 0.005, 0]]), 0.03)
    np.testing.assert_allclose(path, [[0.025, 0, 0], [0.05, 0, 0], [0.075, 0, 0], [0.1, 0, 0], [0.1, 0.005, 0]])


def test_pause_holds_where_the_tool_is_and_abandons_the_push() -> None:
    options = CollectorOptions(**BOX, seed=1)
    collector = PushCollector(options, first_episode=5)
    targets, events = follow(collector, np.array([0.55, 0.0, 0.25]), 60)
    assert events and events[0][1:] == ("start", 5) and collector.recording
    held_at = np.array([0.5, 0.01, 0.1])
    collector.pause(held_at)
    assert not collector.recording
    for _ in range(20):
        np.testing.assert_array_equal(collector.step(np.array([0.7, 0.2, 0.2])).target, held_at)
    collector.resume()
    _, events = follow(collector, held_at, 400)
    assert events[0][1:] == ("start", 5), "the abandoned episode is collected again"


def test_recorded_topics_are_the_mappings() -> None:
    assert recorded_topics(RobotMapping.load("sim")) == {
        "/camera/image_raw": "sensor_msgs/msg/Image", "/gripper/pose": "geometry_msgs/msg/PoseStamped",
        "/gripper/commanded_pose": "geometry_msgs/msg/PoseStamped", "/push/event": "std_msgs/msg/String"}
    tf_arm = recorded_topics(RobotMapping.load("tf_arm"))
    assert tf_arm["/tf"] == tf_arm["/tf_static"] == "tf2_msgs/msg/TFMessage"


def _pose_bytes(x: float) -> bytes:
    types = TYPESTORE.types
    message = types["geometry_msgs/msg/PoseStamped"](
        header=types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                            frame_id="base_link"),
        pose=types["geometry_msgs/msg/Pose"](position=types["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
                                             orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                                               w=1.0)))
    return bytes(TYPESTORE.serialize_cdr(message, "geometry_msgs/msg/PoseStamped"))


def test_episodes_are_bags_numbered_on_after_a_restart(tmp_path: Path) -> None:
    topics = {"/gripper/pose": "geometry_msgs/msg/PoseStamped", "/push/event": "std_msgs/msg/String"}
    recorder = EpisodeRecorder(tmp_path, topics, "/push/event")
    assert recorder.next_index() == 0
    for index in range(2):
        recorder.start(index)
        recorder.event("start", 10**9, {"push": index})
        recorder.write("/gripper/pose", _pose_bytes(0.5 + index), 10**9 + 5)
        recorder.event("end", 2 * 10**9, {"push": index})
        recorder.finish()
    recorder.start(2)
    recorder.write("/gripper/pose", _pose_bytes(0.1), 10**9)
    assert (tmp_path / ".episode_000002.partial").exists()
    recorder.abandon()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode_000000", "episode_000001"]
    (tmp_path / ".episode_000002.partial").mkdir()  # what a killed collector leaves
    restarted = EpisodeRecorder(tmp_path, topics, "/push/event")
    assert restarted.next_index() == 2 and not (tmp_path / ".episode_000002.partial").exists()
    with AnyReader([tmp_path / "episode_000001"]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == topics
        messages = [(c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages()]
    assert messages[1][1].pose.position.x == pytest.approx(1.5)
    assert [m.data for t, m in messages if t == "/push/event"] == [
        '{"event": "start", "stamp_ns": 1000000000, "push": 1}', '{"event": "end", "stamp_ns": 2000000000, "push": 1}']
    with pytest.raises(InputError, match="episode_000001 already exists"):
        restarted.start(1)
