"""An arm's recordings as its drivers write them (``robot_bags.write_arm_bag``): poses in one frame,
pushes found without markers, lost and odd camera frames, read errors, and a re-recording that drops
frames."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from robot_bags import (
    LEAD,
    PUSHES,
    START,
    WORLD_TO_BASE,
    image_time_ms,
    rerecord,
    tcp_in_base,
    write_arm_bag,
)

from vidpred_ros.data.bags import ConversionOptions, read_episodes
from vidpred_ros.data.inspect import inspect_bag
from vidpred_ros.errors import InputError

MS = 1_000_000
CAMERA = "camera: {topic: /camera/color/image_raw/compressed, type: sensor_msgs/msg/CompressedImage}\n"
ACTION = "action: {source: pose, topic: /target_pose}\n"


def mapping(path: Path, state: str) -> str:
    path.write_text(CAMERA + state + ACTION)
    return str(path)


def grid_seconds(episode) -> np.ndarray:
    return (np.arange(episode.info.time_range_ns[0], episode.info.time_range_ns[1] + 1, 100 * MS) - START) / 1e9


def test_inspect_names_each_pose_streams_frame_and_its_suggestion_converts_as_it_is(tmp_path: Path) -> None:
    bag = write_arm_bag(tmp_path / "arm")
    summary = inspect_bag(bag)
    frames = {t.topic: t.frame_id for t in summary.topics}
    assert frames["/target_pose"] == "base_link"
    assert "state: {source: tf, parent: base_link, child: tcp}" in summary.suggested_mapping  # the commands' frame
    assert "action: {source: pose, topic: /target_pose}" in summary.suggested_mapping
    suggested = tmp_path / "suggested.yaml"
    suggested.write_text(summary.suggested_mapping)
    episodes, report = read_episodes(bag, ConversionOptions(robot=str(suggested), image_size=16))
    assert report.segment == "gaps" and len(episodes) == 2  # the two pushes, from the pauses of /target_pose
    for episode in episodes:
        t = grid_seconds(episode)
        np.testing.assert_allclose(episode.states[:, :3], tcp_in_base(t), atol=1e-5)
        np.testing.assert_allclose(episode.actions[:, 0] - episode.states[:, 0], LEAD, atol=1e-5)


def test_poses_in_another_frame_are_moved_into_the_states_or_refused_naming_both(tmp_path: Path) -> None:
    world = mapping(tmp_path / "world.yaml", "state: {source: tf, parent: world, child: tcp}\n")
    episodes, _ = read_episodes(write_arm_bag(tmp_path / "arm"), ConversionOptions(robot=world, image_size=16))
    for episode in episodes:  # the state and the commands, both in world: still 1 cm apart, not 10
        t = grid_seconds(episode)
        np.testing.assert_allclose(episode.states[:, :3], tcp_in_base(t) + WORLD_TO_BASE, atol=1e-5)
        np.testing.assert_allclose(episode.actions[:, 0] - episode.states[:, 0], LEAD, atol=1e-5)
    unlinked = write_arm_bag(tmp_path / "unlinked", target_frame="odom")  # a frame /tf does not know
    with pytest.raises(InputError, match=r"/target_pose is stamped in frame 'odom', the vectors are in 'world' "
                                         r"\(the state's\): no transform between frames 'world' and 'odom'"):
        read_episodes(unlinked, ConversionOptions(robot=world, image_size=16))


def test_one_percent_of_the_camera_frames_lost_costs_at_most_five_percent_and_every_one_is_counted(
        tmp_path: Path) -> None:
    options = ConversionOptions(robot=mapping(tmp_path / "arm.yaml", "state: {source: tf, parent: base_link, "
                                              "child: tcp}\n"), image_size=16)
    whole, whole_report = read_episodes(write_arm_bag(tmp_path / "whole"), options)
    kept = sum(len(e.images) for e in whole)
    for seed in range(3):
        episodes, report = read_episodes(write_arm_bag(tmp_path / f"lossy{seed}", seed=seed, drop=0.01), options)
        assert len(episodes) == len(whole)  # no push lost
        frames = sum(len(e.images) for e in episodes)
        assert frames >= 0.95 * kept, report
        assert frames + sum(report.lost_frames.values()) == kept + sum(whole_report.lost_frames.values())
        lost = sum(report.lost_seconds.values())
        assert report.kept_seconds + lost == pytest.approx(report.recorded_seconds, abs=0.1 * len(episodes))
        for episode in episodes:  # a neighbour stands in for a lost frame: at most one camera period off
            assert np.all(np.abs(np.array([image_time_ms(i) for i in episode.images]) - grid_seconds(episode) * 1e3)
                          <= 37)


def test_images_of_another_size_are_left_out_and_counted(tmp_path: Path) -> None:
    options = ConversionOptions(robot=mapping(tmp_path / "arm.yaml", "state: {source: tf, parent: base_link, "
                                              "child: tcp}\n"), image_size=16)
    episodes, report = read_episodes(write_arm_bag(tmp_path / "odd", odd_sizes=True), options)
    dropped = report.dropped_messages["/camera/color/image_raw/compressed"]
    assert dropped == {"another size or encoding than the camera's 160x128 PNG RGB": 98}  # every second of 196
    assert len(episodes) == 2 and report.lost_frames == {}  # the 15 Hz left still give every grid time an image


def test_read_errors_name_the_bag_the_topic_and_the_position(tmp_path: Path) -> None:
    options = ConversionOptions(robot=mapping(tmp_path / "arm.yaml", "state: {source: tf, parent: base_link, "
                                              "child: tcp}\n"), image_size=16)
    bag = write_arm_bag(tmp_path / "zeroed")
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    data[len(data) * 2 // 5:len(data) * 2 // 5 + 3000] = bytes(3000)  # a chunk's bytes lost, the file's end intact
    mcap.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"bag .*zeroed cannot be read (before its first message|after message \d+ "
                                         r"of topic '/[\w/]+' \(received at \d+ ns\)): \w+Error"):
        read_episodes(bag, options)
    truncated = write_arm_bag(tmp_path / "truncated")
    mcap = next(truncated.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size * 2 // 3])
    with pytest.raises(InputError, match=r"bag .*truncated cannot be read: \w+"):  # refused on opening
        read_episodes(truncated, options)


def test_a_rerecording_that_lost_frames_converts_into_the_same_data(tmp_path: Path) -> None:
    options = ConversionOptions(robot=mapping(tmp_path / "arm.yaml", "state: {source: tf, parent: base_link, "
                                              "child: tcp}\n"), image_size=16)
    original = write_arm_bag(tmp_path / "arm")
    copy = rerecord(original, tmp_path / "rerecorded", "sqlite3", drop_images=0.01)
    first, _ = read_episodes(original, options)
    second, report = read_episodes(copy, options)
    assert [len(e.images) for e in second] == [len(e.images) for e in first]  # 1 % lost, nothing dropped
    for a, b in zip(first, second, strict=True):
        assert a.info.time_range_ns == b.info.time_range_ns
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.actions, b.actions)
        same = [np.array_equal(x, y) for x, y in zip(a.images, b.images, strict=True)]
        assert np.mean(same) >= 0.9  # the rest show a neighbouring frame in place of a lost one
    assert sum(PUSHES[i][1] - PUSHES[i][0] for i in range(2)) * 10 - 2 <= sum(len(e.images) for e in second)
