"""A manifest is checked against itself and its folder before anything is read: its fields against the
arrays' listed shapes, and every path against the folder (nothing absolute, no ``..``, no links)."""

import json
import os
from pathlib import Path

import pytest

from vidpred_ros.data.bags import ConversionOptions
from vidpred_ros.data.convert import convert_all
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.data.shards import verify
from vidpred_ros.errors import InputError


@pytest.fixture
def shards(write_bag, tmp_path: Path) -> Path:
    out = tmp_path / "shards"
    convert_all([write_bag("b0", pushes=2)], out, ConversionOptions(image_size=16), progress=False)
    return out


def edit_manifest(folder: Path, edit) -> None:
    path = folder / "manifest.json"
    manifest = json.loads(path.read_text())
    edit(manifest)
    path.write_text(json.dumps(manifest))


def test_an_image_size_the_arrays_do_not_have_is_refused_by_verify_and_the_loader(shards: Path) -> None:
    assert verify(shards) == []
    edit_manifest(shards, lambda m: m["meta"].update(image_size=128))
    for check in (verify, lambda folder: ShardDataset(folder, sequence_length=4, split="all")):
        with pytest.raises(InputError, match=r"frames.npy is listed as \[\d+, 16, 16, 3\] uint8; meta "
                                             r"\(image_size=128, 5 state and 5 action fields\) needs "
                                             r"\[rows, 128, 128, 3\] uint8"):
            check(shards)


def test_a_frame_count_and_a_rate_that_disagree_are_named(shards: Path) -> None:
    edit_manifest(shards, lambda m: m.update(frames=m["frames"] + 1))
    with pytest.raises(InputError, match=r"frames=\d+, but its shards' arrays hold \d+ rows"):
        verify(shards)
    edit_manifest(shards, lambda m: m.update(frames=m["frames"] - 1))
    edit_manifest(shards, lambda m: m["meta"].update(frame_rate_hz=-10.0))
    with pytest.raises(InputError, match=r"meta.frame_rate_hz=-10.0: a positive size and rate are needed"):
        verify(shards)


def test_a_shard_record_with_another_meta_is_named(shards: Path) -> None:
    record_path = next(shards.glob("*/shard.json"))
    record = json.loads(record_path.read_text())
    record["meta"]["frame_rate_hz"] = 20.0
    record_path.write_text(json.dumps(record))
    assert any("its meta" in p and "is not the manifest's" in p for p in verify(shards))


@pytest.mark.parametrize("outside", ["/etc/passwd", "../../outside.npy", "{name}/../../x/frames.npy",
                                     "{name}/extra.npy"])
def test_files_outside_the_shard_folder_are_refused_before_any_read(shards: Path, outside: str,
                                                                    monkeypatch) -> None:
    def replace(manifest: dict) -> None:
        name, shard = next(iter(manifest["shards"].items()))
        relative = f"{name}/states.npy"
        shard["files"][outside.format(name=name)] = shard["files"].pop(relative)

    edit_manifest(shards, replace)
    read = []
    monkeypatch.setattr("vidpred_ros.data.shards.sha256_file", lambda path: read.append(path) or "0" * 64)
    with pytest.raises(InputError, match="which is not one of its arrays"):
        verify(shards)
    with pytest.raises(InputError, match="which is not one of its arrays"):
        ShardDataset(shards, sequence_length=4, split="all")
    assert read == []


def test_a_shard_name_that_leaves_the_folder_is_refused(shards: Path) -> None:
    def rename(manifest: dict) -> None:
        name = next(iter(manifest["shards"]))
        manifest["shards"]["../elsewhere"] = manifest["shards"].pop(name)

    edit_manifest(shards, rename)
    with pytest.raises(InputError, match=r"shard name '\.\./elsewhere' is not a folder of the shard folder"):
        verify(shards)


def test_a_linked_array_is_refused(shards: Path, tmp_path: Path) -> None:
    states = next(shards.glob("*/states.npy"))
    moved = tmp_path / "elsewhere.npy"
    states.rename(moved)
    os.symlink(moved, states)
    with pytest.raises(InputError, match="a link"):
        verify(shards)
    with pytest.raises(InputError, match="a link"):
        ShardDataset(shards, sequence_length=4, split="all")
