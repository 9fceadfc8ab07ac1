"""Real robots' recordings: robot mappings, TF and joint-state streams, bags without markers,
re-recorded bags, interpolation, normalisation floors, and `vidpred inspect`."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from robot_bags import (
    JOINT_RATES,
    SHOULDER,
    START,
    image_time_ms,
    mapping_file,
    rerecord,
    tool_position,
    tool_yaw,
    write_robot_bag,
)

from vidpred_ros.assets import CONFIG, sample_bag
from vidpred_ros.data.bags import ConversionOptions, read_episodes
from vidpred_ros.data.convert import convert_all
from vidpred_ros.data.inspect import inspect_bag
from vidpred_ros.errors import InputError
from vidpred_ros.robot.mapping import RobotMapping
from vidpred_ros.robot.tracks import PoseTrack, TransformTree, VectorTrack, Window, slerp
from vidpred_ros.robot.vectors import POSE_FIELDS, VectorField, normalisation_scale, pose_to_vector

MS = 1_000_000
WINDOW = Window(30 * MS, 200 * MS)


def test_slerp_and_linear_interpolation_bridge_short_gaps_only() -> None:
    q0, q1 = np.array([0, 0, 0, 1.0]), np.array([0, 0, np.sin(0.5), np.cos(0.5)])  # 0 and 1 rad about z
    half = slerp(q0, q1, np.array(0.5))
    np.testing.assert_allclose(half, [0, 0, np.sin(0.25), np.cos(0.25)], atol=1e-12)
    assert np.array_equal(slerp(q0, q1, np.array(0.0)), q0)
    np.testing.assert_allclose(slerp(q0, -q1, np.array(0.5)), half, atol=1e-12)  # the shorter arc
    stamps = np.array([0, 100, 400]) * MS
    track = VectorTrack(stamps, np.array([[0.0], [1.0], [4.0]]), "x")
    values, valid = track.sample(np.array([50, 100, 250, 420, 450, -20]) * MS, WINDOW)
    np.testing.assert_allclose(values[valid, 0], [0.5, 1.0, 4.0, 0.0])
    assert valid.tolist() == [True, True, False, True, False, True]  # 300 ms apart: a gap, not bridged
    with pytest.raises(InputError, match="not a rotation"):
        PoseTrack(stamps, np.zeros((3, 3)), np.zeros((3, 4)), "/tool")


def test_transform_chains_compose_static_and_dynamic_edges() -> None:
    tree = TransformTree()
    tree.set_static("base", "mount", np.array([1.0, 0, 0]), np.array([0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]))
    tree.set_dynamic("mount", "tool", PoseTrack(np.array([0, 100 * MS]), np.array([[0.5, 0, 0], [1.5, 0, 0]]),
                                                np.tile([0, 0, 0, 1.0], (2, 1)), "tf"))
    position, quaternion, valid = tree.sample("base", "tool", np.array([50 * MS]), WINDOW)
    # The mount is turned 90 degrees about z: the tool's x offset (1.0 at 50 ms) becomes +y in base.
    np.testing.assert_allclose(position[0], [1.0, 1.0, 0.0], atol=1e-12)
    assert valid.all()
    with pytest.raises(InputError, match="no transform chain from 'base' to 'camera'.*frames in the tree"):
        tree.chain("base", "camera")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_tf_arm_bag_converts_with_frames_and_states_agreeing_in_time(tmp_path: Path, storage: str) -> None:
    bag = write_robot_bag(tmp_path / "arm", "tf", storage=storage)
    options = ConversionOptions(robot=str(mapping_file(tmp_path / "arm.yaml", "tf")), image_size=16)
    episodes, report = read_episodes(bag, options)
    assert report.segment == "window" and len(episodes) == 1 and len(episodes[0].images) == 30  # 40 grid points
    episode = episodes[0]
    grid_s = (np.arange(episode.info.time_range_ns[0], episode.info.time_range_ns[1] + 1, 100 * MS) - START) / 1e9
    frame_ms = np.array([image_time_ms(image) for image in episode.images])
    assert np.all(np.abs(frame_ms - grid_s * 1000) <= 17)  # each frame is the camera's nearest to its grid time
    # The state is the composed chain base_link -> shoulder -> tool0 at the grid time, exactly.
    np.testing.assert_allclose(episode.states[:, :3], SHOULDER + tool_position(grid_s), atol=1e-6)
    np.testing.assert_allclose(episode.states[:, 4], tool_yaw(grid_s), atol=1e-5)
    np.testing.assert_allclose(episode.states[:, 3], np.pi / 2, atol=1e-5)  # pointing down
    # No command stream: the action is the state 100 ms later.
    np.testing.assert_allclose(episode.actions[:, :3], SHOULDER + tool_position(grid_s + 0.1), atol=1e-6)


def test_joint_arm_bag_picks_joints_by_name_at_the_grid_times(tmp_path: Path) -> None:
    bag = write_robot_bag(tmp_path / "joints", "joints", camera_gap=(1.43, 1.60))
    options = ConversionOptions(robot=str(mapping_file(tmp_path / "joints.yaml", "joints")), image_size=16,
                                segment="window", window=10)
    episodes, report = read_episodes(bag, options)
    assert report.dropped_grid_points >= 1  # 1.5 s has no frame within 30 ms: the run splits there
    assert [len(e.images) for e in episodes] == [10, 10, 10]  # 0-1.4 s, then 1.7-4.0 s: one window, two
    assert all(not e.info.time_range_ns[0] < START + 1500 * MS < e.info.time_range_ns[1] for e in episodes)
    for episode in episodes:
        grid_s = (np.arange(episode.info.time_range_ns[0], episode.info.time_range_ns[1] + 1, 100 * MS) - START) / 1e9
        for j, name in enumerate(["shoulder", "elbow", "wrist"]):
            np.testing.assert_allclose(episode.states[:, j], 0.5 + JOINT_RATES[name] * grid_s, atol=1e-6)
            np.testing.assert_allclose(episode.actions[:, j], 0.5 + JOINT_RATES[name] * (grid_s + 0.1), atol=1e-6)
        frame_ms = np.array([image_time_ms(image) for image in episode.images])
        assert np.all(np.abs(frame_ms - grid_s * 1000) <= 17)


def test_the_shipped_mappings_load_and_name_their_vector_layout() -> None:
    for name in ("sim", "tf_arm", "joint_arm"):
        mapping = RobotMapping.load(name)
        assert mapping.name == name and mapping.state_fields == mapping.action_fields
    assert RobotMapping.load("sim").state_fields == POSE_FIELDS
    assert [f.unit for f in RobotMapping.load("joint_arm").state_fields] == ["rad"] * 6


@pytest.mark.parametrize("text,message", [
    ("camera: {topic: /c}\nstate: {source: joints, topic: /j}\naction: {source: next_state}\n",
     "state.joints is needed with source 'joints'"),
    ("camera: {topic: /c}\nstate: {source: odometry}\naction: {source: next_state}\n", "state.source must be one of"),
    ("camera: {topic: /c, type: sensor_msgs/msg/PointCloud2}\nstate: {source: pose, topic: /p}\n"
     "action: {source: next_state}\n", "camera.type must be one of"),
    ("camera: {topic: /c}\nstate: {source: pose, topic: /p}\naction: {source: joints, topic: /j}\n",
     "action.source joints needs state.source joints"),
    ("camera: {topic: /c}\nstate: {source: pose, topic: /p}\n", "lacks the field 'action'"),
    ("camera: {topic: /c}\nstate: {source: pose, topic: /p}\naction: {source: next_state}\nspeed: 3\n",
     "unknown field"),
])
def test_bad_mappings_are_named(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        RobotMapping.load(path)
    with pytest.raises(InputError, match="no shipped robots config 'forklift'"):
        RobotMapping.load("forklift")


def test_bags_without_push_events_convert_and_say_how(write_bag) -> None:
    bag = write_bag(events=False)  # the simulator's topics, without its event topic
    episodes, report = read_episodes(bag, ConversionOptions(image_size=16, window=10))
    # auto: the pauses of the commanded stream between the pushes
    assert report.segment == "gaps" and [len(e.images) for e in episodes] == [21, 21]
    assert report.lost_frames == {} and report.lost_seconds["outside the pushes"] == pytest.approx(1.5, abs=0.15)
    episodes, report = read_episodes(bag, ConversionOptions(image_size=16, segment="window", window=10))
    assert report.segment == "window" and len(episodes) == 4  # two windows of 10 from each 21-frame push
    assert report.lost_frames == {"past a piece's last full window": 2,  # 21 = 2 x 10 + 1, twice
                                  "no image within the tolerance (or one camera period)": 14}  # the pause
    with pytest.raises(InputError, match="no push events .* use --segment gaps or window"):
        read_episodes(bag, ConversionOptions(image_size=16, segment="events"))


@pytest.mark.parametrize("storage,strip", [("mcap", False), ("sqlite3", False), ("mcap", True)])
def test_a_rerecorded_bag_gives_the_same_shards(tmp_path: Path, storage: str, strip: bool) -> None:
    """ros2 bag play + record keeps header stamps and renews receive times; events without their own
    stamp (``strip``) are moved by the camera's receive-minus-header offset."""
    original = sample_bag("novel")
    copy = rerecord(original, tmp_path / "rerecorded", storage, strip_event_stamps=strip)
    a, b = tmp_path / "a", tmp_path / "b"
    convert_all([original], a, progress=False)
    convert_all([copy], b, progress=False)
    for name in ("frames", "states", "actions", "episodes"):
        first, second = (np.load(next(d.glob(f"*/{name}.npy"))) for d in (a, b))
        assert np.array_equal(first, second), name

    def strip_source(folder: Path) -> list[dict]:
        return [{key: value for key, value in episode.items() if key not in ("source_bag", "id", "shard")}
                for episode in json.loads((folder / "manifest.json").read_text())["episodes"]]

    assert strip_source(a) == strip_source(b) and len(strip_source(a)) == 4


def test_normalisation_floor_keeps_a_near_constant_angle_in_range() -> None:
    """A pitch that barely moves in training (std 3.2e-4 rad) and a 0.03 rad measured-vs-commanded offset."""
    std = (0.05, 0.05, 0.04, 3.2e-4, 0.2)
    scale = normalisation_scale(std, POSE_FIELDS)
    assert scale[:3] == std[:3] and scale[4] == 0.2  # moving dimensions keep their own spread
    assert 0.03 / scale[3] < 3 and 0.03 / std[3] > 50
    assert normalisation_scale((1e-9,), (VectorField("gripper", "m"),)) == (0.01,)
    with pytest.raises(InputError, match="unit"):
        normalisation_scale((1.0,), (VectorField("force", "N"),))


def test_inspect_names_the_streams_and_suggests_a_mapping_that_converts(tmp_path: Path) -> None:
    bag = write_robot_bag(tmp_path / "arm", "tf", seconds=3.0)
    summary = inspect_bag(bag)
    topics = {t.topic: t for t in summary.topics}
    camera, tf = topics["/camera/color/image_raw/compressed"], topics["/tf"]
    assert camera.role == "camera" and 28 < camera.rate_hz < 32 and tf.role == "tf" and 95 < tf.rate_hz < 105
    assert 5 <= camera.receive_minus_header_ms["min"] and camera.receive_minus_header_ms["max"] <= 40
    assert tf.frames == ("shoulder -> tool0",) and topics["/tf_static"].frames == ("base_link -> shoulder",)
    suggested = tmp_path / "suggested.yaml"
    suggested.write_text(summary.suggested_mapping)
    assert yaml.safe_load(summary.suggested_mapping)["state"] == {"source": "tf", "parent": "base_link",
                                                                  "child": "tool0"}
    episodes, _ = read_episodes(bag, ConversionOptions(robot=str(suggested), image_size=16))
    assert len(episodes) == 1


def test_conversion_errors_point_to_inspect(write_bag, tmp_path: Path) -> None:
    bag = write_bag(events=False)
    with pytest.raises(InputError, match="vidpred inspect BAG"):
        read_episodes(bag, ConversionOptions(robot="tf_arm"))


def test_shipped_sim_mapping_matches_the_recorded_vectors() -> None:
    episodes, _ = read_episodes(sample_bag("seen"), ConversionOptions(robot=str(CONFIG / "robots" / "sim.yaml")))
    assert episodes[0].states.shape[1] == len(POSE_FIELDS)
    down = pose_to_vector(np.zeros(3), np.array([1.0, 0, 0, 0]))
    assert abs(episodes[0].states[0, 3] - down[3]) < 0.1
