"""Importers of the push and BAIR TFRecord formats, on small files written in those formats."""

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from tfrecord import TFRecordWriter

from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import convert_all
from vidpred_ros.data.shards import load_manifest, verify
from vidpred_ros.errors import InputError


def jpeg(value: int) -> bytes:
    image = np.full((512, 640, 3), value, dtype=np.uint8)
    image[:, :64] = 0   # cropped away by the centre crop
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="JPEG", quality=95)
    return buffer.getvalue()


def write_push(path: Path, examples: int = 2, steps: int = 4) -> None:
    writer = TFRecordWriter(str(path))
    for e in range(examples):
        record = {}
        for i in range(steps):
            record[f"move/{i}/image/encoded"] = (jpeg(20 * i + 5 * e), "byte")
            record[f"move/{i}/endeffector/vec_pitch_yaw"] = ([float(i), 1, 2, 3, 4 + e], "float")
            record[f"move/{i}/commanded_pose/vec_pitch_yaw"] = ([float(i) + 0.5, 1, 2, 3, 4], "float")
        writer.write(record)
    writer.close()


def write_bair(path: Path, steps: int = 5) -> None:
    writer = TFRecordWriter(str(path))
    record = {}
    for i in range(steps):
        record[f"{i}/image_main/encoded"] = (np.full((64, 64, 3), i * 10, dtype=np.uint8).tobytes(), "byte")
        record[f"{i}/image_aux1/encoded"] = (np.zeros((64, 64, 3), dtype=np.uint8).tobytes(), "byte")
        record[f"{i}/action"] = ([0.1 * i, 0, 0, 1], "float")
        record[f"{i}/endeffector_pos"] = ([i, 2, 3], "float")
    writer.write(record)
    writer.close()


def test_push_format_with_the_papers_splits(tmp_path: Path) -> None:
    files = [tmp_path / "push_train.tfrecord-00000-of-00264", tmp_path / "push_testnovel.tfrecord-00000-of-00010"]
    for f in files:
        write_push(f)
    result = convert_all(files, tmp_path / "shards", ConversionOptions(image_size=64), kind="push", progress=False)
    assert result.failed == {} and result.frames == 16
    manifest = load_manifest(tmp_path / "shards")
    assert verify(tmp_path / "shards") == []
    splits = {(e.split, e.objects) for e in manifest.episodes}
    assert splits == {("push_train", "seen"), ("push_testnovel", "novel")}
    name = manifest.episodes[0].shard
    frames = np.load(tmp_path / "shards" / name / "frames.npy")
    states = np.load(tmp_path / "shards" / name / "states.npy")
    assert frames.shape == (8, 64, 64, 3)
    assert abs(int(frames[1].mean()) - 20) <= 2 and frames[1].min() > 10  # the black border was cropped off
    assert states[1].tolist() == [1, 1, 2, 3, 4]


def test_bair_format(tmp_path: Path) -> None:
    path = tmp_path / "traj_256_to_511.tfrecords"
    write_bair(path)
    convert_all([path], tmp_path / "shards", ConversionOptions(image_size=64), kind="bair", progress=False)
    manifest = load_manifest(tmp_path / "shards")
    assert manifest.meta.state_dim == 3 and manifest.meta.action_dim == 4 and manifest.frames == 5
    name = manifest.episodes[0].shard
    assert np.array_equal(np.load(tmp_path / "shards" / name / "frames.npy")[3], np.full((64, 64, 3), 30, np.uint8))


def test_bad_files_are_named(tmp_path: Path) -> None:
    from vidpred_ros.data.tfrecord_import import FORMATS, read_tfrecord
    bair = tmp_path / "bair.tfrecords"
    write_bair(bair)
    with pytest.raises(InputError, match="has no 'move/0/image/encoded'; is this the 'push' format"):
        read_tfrecord(bair, FORMATS["push"], 64)
    broken = tmp_path / "broken.tfrecord"
    broken.write_bytes(bair.read_bytes()[:100])
    with pytest.raises(InputError, match="broken.tfrecord"):
        read_tfrecord(broken, FORMATS["bair"], 64)
    garbled = tmp_path / "garbled.tfrecord"
    writer = TFRecordWriter(str(garbled))
    writer.write({"move/0/image/encoded": (b"\xff\xd8 not a jpeg", "byte"),
                  "move/0/endeffector/vec_pitch_yaw": ([0.0] * 5, "float"),
                  "move/0/commanded_pose/vec_pitch_yaw": ([0.0] * 5, "float")})
    writer.close()
    with pytest.raises(InputError, match=r"garbled.tfrecord: example 0: 'move/0/image/encoded', an image of 13 "
                                         r"bytes cannot be decoded"):
        read_tfrecord(garbled, FORMATS["push"], 64)


def test_states_that_are_not_finite_or_absurd_are_named(tmp_path: Path) -> None:
    from vidpred_ros.data.tfrecord_import import FORMATS, read_tfrecord
    for value, shown in ((float("nan"), "nan"), (3e5, "300000")):
        path = tmp_path / "bad.tfrecord"
        writer = TFRecordWriter(str(path))
        writer.write({"move/0/image/encoded": (jpeg(5), "byte"),
                      "move/0/endeffector/vec_pitch_yaw": ([0.0, 0.0, value, 0.0, 0.0], "float"),
                      "move/0/commanded_pose/vec_pitch_yaw": ([0.0] * 5, "float")})
        writer.close()
        with pytest.raises(InputError, match=rf"bad.tfrecord: example 0: 'move/0/endeffector/vec_pitch_yaw'\[2\] = "
                                             rf"{shown}.*: every value must be finite and within \+-1000"):
            read_tfrecord(path, FORMATS["push"], 64)


def test_an_import_that_cannot_write_names_the_file_and_the_cause(tmp_path: Path, monkeypatch, capsys) -> None:
    from vidpred_ros.cli import main
    source = tmp_path / "push.tfrecord"
    write_push(source)

    def no_space(source, target):
        raise OSError(28, "No space left on device", str(target))

    monkeypatch.setattr("vidpred_ros.fileio.os.rename", no_space)
    assert main(["import-tfrecord", str(source), "--format", "push", "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot be written: no space left on the device" in err, err
    with pytest.raises(InputError, match="did not finish"):  # nothing was written: no manifest
        verify(tmp_path / "out")
