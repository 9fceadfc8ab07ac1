"""Bag conversion: storages, sync, segmentation, shards, resume, determinism and bad input."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from vidpred_ros.assets import CONFIG
from vidpred_ros.data.bags import ConversionOptions, read_episodes
from vidpred_ros.data.convert import BatchOptions, convert_all, convert_source
from vidpred_ros.data.shards import load_manifest, verify
from vidpred_ros.errors import InputError
from vidpred_ros.robot.sync import complete_runs, grid, nearest

OPTIONS = ConversionOptions(image_size=16)


def test_images_nearest_within_tolerance_and_runs_split_at_gaps() -> None:
    camera = np.array([0, 33, 67, 100, 133, 167, 200, 233, 267, 300, 600, 633, 667, 700, 733, 767, 800]) * 10**6
    times = grid(camera, 0, 800 * 10**6, 100 * 10**6, 30 * 10**6)
    index, error = nearest(camera, times)
    runs, dropped = complete_runs(error <= 30 * 10**6, min_length=2)
    assert [list(times[r.begin:r.stop] // 10**6) for r in runs] == [[0, 100, 200, 300], [600, 700, 800]]
    assert dropped == 2  # 400 and 500 ms: no camera frame within 30 ms
    assert list(camera[index[runs[0].begin:runs[0].stop]] // 10**6) == [0, 100, 200, 300]
    runs, dropped = complete_runs(error <= 30 * 10**6, min_length=4)
    assert len(runs) == 1 and dropped == 5


@pytest.mark.parametrize("storage,compress", [("mcap", False), ("mcap", True), ("sqlite3", False),
                                              ("sqlite3", True)])
def test_30hz_camera_resampled_to_10hz_in_every_storage(write_bag, storage, compress) -> None:
    bag = write_bag(storage=storage, compress=compress)
    episodes, report = read_episodes(bag, OPTIONS)
    assert len(episodes) == 2 and report.frames == 42
    for push, episode in enumerate(episodes):
        assert episode.images.shape == (21, 16, 16, 3) and episode.images.dtype == np.uint8
        # Frame k shows time 0.1 k (red channel = 10 t): picked 100 ms apart from a 30 Hz camera.
        t0 = push * 3.5
        assert list(episode.images[:, 0, 0, 0]) == [int(round((t0 + k / 10) * 10)) % 256 for k in range(21)]
        np.testing.assert_allclose(episode.states[:, 0], t0 + np.arange(21) / 10, atol=1e-5)
        np.testing.assert_allclose(episode.actions[:, 0], t0 + np.arange(21) / 10 + 0.1, atol=1e-5)
        assert episode.info.sync_error_ms["image"]["max"] <= 4.0
        assert episode.info.push == {"push": push, "motion": "push", "objects": "seen"}
        assert episode.info.topics["image"] == "/camera/image_raw"


@pytest.mark.parametrize("kwargs", [{"encoding": "bgr8", "pad": 4}, {"encoding": "rgba8"}, {"encoding": "rgb16"},
                                    {"compressed": "png"}])
def test_encodings_give_the_same_frames(write_bag, tmp_path: Path, kwargs) -> None:
    reference, _ = read_episodes(write_bag("ref"), OPTIONS)
    options = OPTIONS
    if "compressed" in kwargs:  # the mapping names the camera's message type
        mapping = tmp_path / "compressed.yaml"
        mapping.write_text((CONFIG / "robots" / "sim.yaml").read_text().replace("msg/Image", "msg/CompressedImage"))
        options = ConversionOptions(image_size=16, robot=str(mapping))
    other, _ = read_episodes(write_bag("other", **kwargs), options)
    assert np.array_equal(reference[0].images, other[0].images)


def test_bare_mcap_file_and_split_bag(write_bag, tmp_path: Path) -> None:
    bag = write_bag("whole", storage="mcap")
    bare = tmp_path / "recorded_elsewhere.mcap"
    shutil.copy(bag / "whole.mcap", bare)
    whole, _ = read_episodes(bag, OPTIONS)
    assert np.array_equal(read_episodes(bare, OPTIONS)[0][1].images, whole[1].images)
    # A split bag: two sqlite3 files of one recording, listed in one metadata.yaml.
    first = write_bag("part0", storage="sqlite3", pushes=1)
    second = write_bag("part1", storage="sqlite3", pushes=2)
    split = tmp_path / "split"
    split.mkdir()
    shutil.copy(first / "part0.db3", split / "split_0.db3")
    shutil.copy(second / "part1.db3", split / "split_1.db3")
    meta = yaml.safe_load((second / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    first_info = yaml.safe_load((first / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    info["relative_file_paths"] = ["split_0.db3", "split_1.db3"]
    info["files"] = [dict(first_info["files"][0], path="split_0.db3"), dict(info["files"][0], path="split_1.db3")]
    (split / "metadata.yaml").write_text(yaml.safe_dump(meta))
    episodes, _ = read_episodes(split, OPTIONS)
    # Push 0 is in both files: its messages and events merge by stamp into one episode; push 1 follows.
    assert [e.info.push["push"] for e in episodes] == [0, 1]


@pytest.mark.parametrize("segment,expected", [("events", 2), ("gaps", 2), ("window", 4)])
def test_segmentations(write_bag, segment, expected) -> None:
    bag = write_bag(events=segment == "events", push_s=2.0)
    options = ConversionOptions(image_size=16, segment=segment, window=10)
    episodes, _ = read_episodes(bag, options)
    assert len(episodes) == expected
    assert all(len(e.images) == (10 if segment == "window" else 21) for e in episodes)


def test_gap_in_the_camera_splits_the_push_and_short_runs_are_dropped(write_bag) -> None:
    bag = write_bag(pushes=1, push_s=3.0, camera_gap=(1.55, 1.85))
    episodes, report = read_episodes(bag, ConversionOptions(image_size=16, min_frames=10))
    assert [len(e.images) for e in episodes] == [16, 12]  # 1.6, 1.7, 1.8 s have no frame within 30 ms
    assert report.dropped_grid_points == 3
    episodes, report = read_episodes(bag, ConversionOptions(image_size=16, min_frames=14))
    assert [len(e.images) for e in episodes] == [16] and report.dropped_grid_points == 15


def test_shards_are_verified_byte_identical_and_resumable(write_bag, tmp_path: Path) -> None:
    bags = [write_bag("a"), write_bag("b", pushes=1)]
    first = convert_all(bags, tmp_path / "s1", OPTIONS, progress=False)
    assert first.failed == {} and len(first.converted) == 2
    manifest = load_manifest(tmp_path / "s1")
    assert manifest.frames == 63 and len(manifest.episodes) == 3
    assert manifest.meta.image_size == 16 and manifest.meta.state_dim == manifest.meta.action_dim == 5
    episode = json.loads((tmp_path / "s1" / "manifest.json").read_text())["episodes"][0]
    assert {"source_bag", "topics", "time_range_ns", "sync_error_ms", "start", "length"} <= set(episode)
    frames = [info for shard in manifest.shards.values() for name, info in shard.files.items()
              if name.endswith("frames.npy")]
    assert frames[0].dtype == "uint8" and frames[0].shape[1:] == (16, 16, 3)
    states = np.concatenate([np.load(p) for p in sorted((tmp_path / "s1").glob("*/states.npy"))])
    np.testing.assert_allclose(manifest.stats.state_mean, states.mean(0), rtol=1e-5)
    assert verify(tmp_path / "s1") == []
    # Same input, byte-identical output.
    convert_all(bags, tmp_path / "s2", OPTIONS, progress=False)
    for path in sorted((tmp_path / "s1").rglob("*")):
        if path.is_file():
            assert path.read_bytes() == (tmp_path / "s2" / path.relative_to(tmp_path / "s1")).read_bytes()
    # A rerun skips finished bags.
    again = convert_all(bags, tmp_path / "s1", OPTIONS, progress=False)
    assert again.converted == () and len(again.skipped) == 2
    # A flipped byte is caught.
    target = sorted((tmp_path / "s1").glob("*/frames.npy"))[0]
    data = bytearray(target.read_bytes())
    data[-1] ^= 0xFF
    target.write_bytes(bytes(data))
    problems = verify(tmp_path / "s1")
    assert len(problems) == 1 and "frames.npy: sha256" in problems[0]


def test_bad_bags_are_named_and_keep_going_converts_the_rest(write_bag, tmp_path: Path) -> None:
    good = write_bag("good")
    truncated = write_bag("truncated")
    mcap = truncated / "truncated.mcap"
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    wrong_type = write_bag("wrongtype", state_type="std_msgs/msg/String")
    no_events = write_bag("noevents", events=False)
    event_options = ConversionOptions(image_size=16, segment="events")
    empty = tmp_path / "empty"
    from rosbags.rosbag2 import Writer
    with Writer(empty, version=9):
        pass
    cases = {truncated: "truncated cannot be read",
             wrong_type: "state/action topic '/gripper/pose' has type std_msgs/msg/String",
             no_events: "no push events", empty: "empty is empty", tmp_path / "nothere": "does not exist"}
    for bag, message in cases.items():
        with pytest.raises(InputError, match=message):
            read_episodes(bag, event_options)
    other = tmp_path / "cam.yaml"
    other.write_text((CONFIG / "robots" / "sim.yaml").read_text().replace("/camera/image_raw", "/cam"))
    with pytest.raises(InputError, match=r"camera topic '/cam' is missing; .* `vidpred inspect BAG`"):
        read_episodes(good, ConversionOptions(robot=str(other)))
    out = tmp_path / "shards"
    with pytest.raises(InputError, match="truncated"):
        convert_all([truncated, good], out, OPTIONS, progress=False)
    result = convert_all([good, truncated, wrong_type], out, OPTIONS, BatchOptions(keep_going=True), progress=False)
    assert result.converted == (str(good),) and set(result.failed) == {str(truncated), str(wrong_type)}
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []  # no partial shard
    assert verify(out) == [] and len(load_manifest(out).episodes) == 2


def test_markers_stamped_between_frames_keep_the_grid_on_the_frames(write_bag) -> None:
    """A collector stamps its markers with its own timer, 48 ms after a 10 Hz camera's frames here: a grid
    laid from the marker would sit 45-51 ms from every frame (jitter 3 ms) and lose those past the
    49 ms tolerance; laid from the frame nearest the marker it keeps all of them, within the jitter."""
    bag = write_bag(camera_hz=10.0, event_offset_s=0.048)
    episodes, report = read_episodes(bag, OPTIONS)
    assert report.dropped_grid_points == 0, report.lost_frames
    for episode in episodes:  # from the frame 48 ms before the marker or the one 52 ms after it (jitter)
        assert len(episode.images) in (20, 21)
        assert episode.info.sync_error_ms["image"]["max"] <= 6.0, episode.info.sync_error_ms


def test_a_bag_without_a_long_enough_push_says_why_each_grid_point_was_lost(write_bag, tmp_path: Path) -> None:
    bag = write_bag(pushes=1, camera_hz=10.0, camera_gap=(0.45, 1.45))  # pieces of 5 and 6 frames
    with pytest.raises(InputError, match=r"bag .*bag: no synchronised push of at least 10 frames \(segmentation "
                                         r"events, dropped 21 grid points: 10 no image within the tolerance "
                                         r"\(or one camera period\); 11 a piece shorter than min_frames\)"):
        convert_source("bag", bag, tmp_path / "shards", OPTIONS)
    assert not (tmp_path / "shards").exists()
