"""LeRobot datasets in and out, against lerobot's own writer and loader (``lerobot_reference.py``).

lerobot runs in an environment of its own (its pins hold torch below the one in use): the Python named by
``VIDPRED_LEROBOT_PYTHON``, or ``.venv-lerobot`` beside the checkout (.ci/run makes it; docs/data.md says how).
The round trip through our own reader and writer runs everywhere pyarrow and PyAV are.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyarrow")
pytest.importorskip("av")

from vidpred_ros.assets import sample_bag
from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import convert_all
from vidpred_ros.data.lerobot import ExportOptions, LeRobotMapping, export_lerobot, read_lerobot
from vidpred_ros.data.shards import load_manifest, read_episode
from vidpred_ros.errors import InputError
from vidpred_ros.robot.preprocess import crop_and_resize

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = Path(__file__).with_name("lerobot_reference.py")
#: What AV1 at crf 30 (lerobot's default) keeps: 30.3 dB of the simulator's 64 px frames, 42.8 dB of the
#: reference's smooth 128x96 picture, as measured; the bound leaves room for another encoder build.
VIDEO_PSNR_DB = 28.0


def _reference_python() -> str | None:
    given = os.environ.get("VIDPRED_LEROBOT_PYTHON")
    local = ROOT / ".venv-lerobot" / "bin" / "python"
    return given or (str(local) if local.exists() else None)


LEROBOT = _reference_python()
needs_lerobot = pytest.mark.skipif(LEROBOT is None, reason="no lerobot environment: set VIDPRED_LEROBOT_PYTHON "
                                                           "or make .venv-lerobot (docs/data.md)")


def reference(*args: str) -> None:
    result = subprocess.run([LEROBOT, str(REFERENCE), *args], capture_output=True, text=True, timeout=600)
    if result.returncode != 0 and "Could not load libtorchcodec" in result.stderr:
        pytest.skip("lerobot's video decoder (torchcodec) finds no FFmpeg libraries: install them (docs/data.md)")
    assert result.returncode == 0, result.stderr[-3000:]


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0 ** 2 / max(mse, 1e-12)))


@pytest.fixture(scope="module")
def written_by_lerobot(tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    """A video and an image dataset of 3 episodes written by lerobot, with what was written."""
    out = {}
    for storage in ("video", "image"):
        folder = tmp_path_factory.mktemp(storage)
        reference("write", str(folder / "dataset"), str(folder / "truth.npz"), "--storage", storage, "--fps", "30")
        out[storage] = folder / "dataset", dict(np.load(folder / "truth.npz"))
    return out


@needs_lerobot
@pytest.mark.parametrize("storage", ["video", "image"])
def test_datasets_written_by_lerobot_import_with_their_frames_states_and_actions(written_by_lerobot,
                                                                                storage: str) -> None:
    dataset, truth = written_by_lerobot[storage]
    episodes, report, (state_fields, action_fields) = read_lerobot(dataset, LeRobotMapping(), 64, 30.0, 1)
    assert [f.name for f in state_fields] == [f.name for f in action_fields] == [
        "shoulder_pan.pos", "shoulder_lift.pos", "elbow_flex.pos", "wrist_flex.pos", "wrist_roll.pos", "gripper.pos"]
    assert report.episodes == 3 and report.frames == report.images_in_bag == len(truth["states"])
    assert [e.info.task for e in episodes] == ["push the block right", "push the block left", "push the block right"]
    index = truth["episode_index"]
    for n, episode in enumerate(episodes):
        rows = index == n
        np.testing.assert_array_equal(episode.states, truth["states"][rows])
        np.testing.assert_array_equal(episode.actions, truth["actions"][rows])
        expected = np.stack([crop_and_resize(image, 64) for image in truth["images"][rows]])
        if storage == "image":  # PNG: lossless
            np.testing.assert_array_equal(episode.images, expected)
        else:
            assert psnr(episode.images, expected) >= VIDEO_PSNR_DB


@needs_lerobot
def test_a_30_fps_dataset_is_resampled_to_10_hz_as_bags_are(written_by_lerobot) -> None:
    dataset, truth = written_by_lerobot["image"]
    episodes, _, _ = read_lerobot(dataset, LeRobotMapping(state_names=("gripper.pos", "shoulder_pan.pos"),
                                                          unit="deg"), 64, 10.0, 1)
    first = truth["episode_index"] == 0
    assert len(episodes[0].states) == 4  # 12 frames at 30 fps: 0, 3, 6, 9
    np.testing.assert_allclose(episodes[0].states, np.deg2rad(truth["states"][first][::3][:, [5, 0]]), rtol=1e-6)
    np.testing.assert_allclose(episodes[0].actions, np.deg2rad(truth["actions"][first][::3][:, [5, 0]]), rtol=1e-6)


@pytest.fixture(scope="module")
def sample_shards(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("shards") / "shards"
    convert_all([sample_bag("seen")], out, ConversionOptions(), progress=False)
    return out


@needs_lerobot
@pytest.mark.parametrize("storage", ["video", "image"])
def test_exported_shards_load_in_lerobot(sample_shards: Path, tmp_path: Path, storage: str) -> None:
    out = tmp_path / "dataset"
    report = export_lerobot(sample_shards, out, ExportOptions(storage=storage, task="push"))
    reference("load", str(out), str(tmp_path / "loaded.npz"))
    loaded = np.load(tmp_path / "loaded.npz")
    manifest = load_manifest(sample_shards)
    episodes = [read_episode(sample_shards, entry) for entry in manifest.episodes]
    frames = np.concatenate([e.images for e in episodes])
    assert report["frames"] == len(frames) == len(loaded["states"])
    np.testing.assert_array_equal(loaded["states"], np.concatenate([e.states for e in episodes]))
    np.testing.assert_array_equal(loaded["actions"], np.concatenate([e.actions for e in episodes]))
    np.testing.assert_array_equal(loaded["episode_index"], np.concatenate([np.full(len(e.images), i)
                                                                           for i, e in enumerate(episodes)]))
    assert int(loaded["fps"]) == 10 and set(loaded["tasks"]) == {"push"}
    assert list(loaded["state_names"]) == [f.name for f in manifest.meta.state_fields]
    if storage == "image":
        np.testing.assert_array_equal(loaded["images"], frames)
    else:
        assert psnr(loaded["images"], frames) >= VIDEO_PSNR_DB


@pytest.mark.parametrize("storage", ["video", "image"])
def test_export_then_import_gives_the_shards_back(sample_shards: Path, tmp_path: Path, storage: str) -> None:
    export_lerobot(sample_shards, tmp_path / "dataset", ExportOptions(storage=storage))
    episodes, _, fields = read_lerobot(tmp_path / "dataset", LeRobotMapping(unit="rad"), 64, 10.0, 1)
    manifest = load_manifest(sample_shards)
    originals = [read_episode(sample_shards, entry) for entry in manifest.episodes]
    assert len(episodes) == len(originals)
    assert [f.name for f in fields[0]] == [f.name for f in manifest.meta.state_fields]
    for ours, original in zip(episodes, originals, strict=True):
        np.testing.assert_array_equal(ours.states, original.states)
        np.testing.assert_array_equal(ours.actions, original.actions)
        if storage == "image":
            np.testing.assert_array_equal(ours.images, original.images)
        else:
            assert psnr(ours.images, original.images) >= VIDEO_PSNR_DB


def test_exporting_video_leaves_the_process_scheduling_as_it_was(sample_shards: Path, tmp_path: Path) -> None:
    """SVT-AV1 turns the thread that encodes real-time where it may (root): the busy children a process starts
    afterwards would then starve every other process of the machine."""
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    export_lerobot(sample_shards, tmp_path / "dataset", ExportOptions(storage="video"))
    assert (os.sched_getscheduler(0), os.sched_getparam(0)) == before


def test_a_bag_exports_through_the_converter(tmp_path: Path) -> None:
    report = export_lerobot(sample_bag("novel"), tmp_path / "dataset", ExportOptions(storage="image"))
    info = json.loads((tmp_path / "dataset" / "meta" / "info.json").read_text())
    assert info["total_frames"] == report["frames"] > 0 and info["fps"] == 10
    assert not list(tmp_path.glob(".dataset*")), "the staging folder was left"


def test_bad_datasets_are_refused_naming_the_file_or_feature(sample_shards: Path, tmp_path: Path) -> None:
    dataset = tmp_path / "dataset"
    export_lerobot(sample_shards, dataset, ExportOptions(storage="video"))
    with pytest.raises(InputError, match="already exists"):
        export_lerobot(sample_shards, dataset)
    with pytest.raises(InputError, match="no state feature 'observation.joints'.*'observation.state'"):
        read_lerobot(dataset, LeRobotMapping(state="observation.joints"), 64, 10.0, 1)
    with pytest.raises(InputError, match="has no entries \\['elbow'\\]"):
        read_lerobot(dataset, LeRobotMapping(state_names=("elbow",)), 64, 10.0, 1)
    with pytest.raises(InputError, match="cannot give 30 Hz"):
        read_lerobot(dataset, LeRobotMapping(), 64, 30.0, 1)
    info_path = dataset / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info_path.write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(InputError, match=f"{info_path}: codebase_version 'v2.1'"):
        read_lerobot(dataset, LeRobotMapping(), 64, 10.0, 1)
    info_path.write_text(json.dumps(info))
    video = next((dataset / "videos").rglob("*.mp4"))
    video.write_bytes(b"not a video")
    with pytest.raises(InputError, match=f"video {video} cannot be decoded"):
        read_lerobot(dataset, LeRobotMapping(), 64, 10.0, 1)
    video.unlink()
    with pytest.raises(InputError, match=f"video {video} is missing"):
        read_lerobot(dataset, LeRobotMapping(), 64, 10.0, 1)
    data = next((dataset / "data").rglob("*.parquet"))
    data.write_bytes(b"PAR1 broken")
    with pytest.raises(InputError, match=f"{data}: cannot be read as parquet"):
        read_lerobot(dataset, LeRobotMapping(), 64, 10.0, 1)
    info_path.unlink()
    with pytest.raises(InputError, match=f"LeRobot dataset {dataset}: meta/info.json is missing"):
        read_lerobot(dataset, LeRobotMapping(), 64, 10.0, 1)


def test_import_lerobot_writes_a_shard_per_dataset(sample_shards: Path, tmp_path: Path) -> None:
    export_lerobot(sample_shards, tmp_path / "dataset", ExportOptions(storage="image", task="push"))
    result = subprocess.run([str(Path(sys.executable).parent / "vidpred"), "import-lerobot", str(tmp_path / "dataset"),
                             "--out", str(tmp_path / "shards"), "--quiet", "--json"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    manifest = load_manifest(tmp_path / "shards")
    assert len(manifest.episodes) == len(load_manifest(sample_shards).episodes)
    assert {e.task for e in manifest.episodes} == {"push"} and {e.format for e in manifest.episodes} == {"lerobot"}


def test_a_name_that_is_no_folder_is_a_hub_repo_id_and_its_failure_is_named(tmp_path: Path) -> None:
    from vidpred_ros.data.lerobot import dataset_folder

    assert dataset_folder(str(tmp_path)) == tmp_path
    with pytest.raises(InputError, match="nobody-here/no-such-dataset is not a folder"):
        dataset_folder("nobody-here/no-such-dataset")  # no huggingface_hub, no network, or no such repo
