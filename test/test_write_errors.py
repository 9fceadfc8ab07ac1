"""Writes that fail (a full disk, no permission) end in one line naming the file and the cause, and leave
nothing that a reader would take for a whole result: on a small real file system where the test may mount
one (root), and with the failure injected where it cannot."""

import errno
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from vidpred_ros import assets
from vidpred_ros.assets import sample_bag
from vidpred_ros.cli import main
from vidpred_ros.data.shards import verify
from vidpred_ros.errors import InputError
from vidpred_ros.train.run_folder import RunFolder

BAGS = [str(sample_bag("seen")), str(sample_bag("novel"))]


def one_error_line(capsys, verb: str) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"vidpred {verb}: error: "), err
    return err


@pytest.fixture
def small_disk(tmp_path: Path):
    """A 3 MiB tmpfs, where this process may mount one."""
    folder = tmp_path / "small"
    folder.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(folder)],
                             capture_output=True).returncode == 0 if os.geteuid() == 0 else False
    if not mounted:
        pytest.skip("cannot mount a small file system here (needs root); the injected failures below run")
    yield folder
    subprocess.run(["umount", "-l", str(folder)], check=False)


def test_a_conversion_onto_a_full_disk_is_refused_until_resumed(small_disk: Path, capsys) -> None:
    out = small_disk / "shards"
    assert main(["bag2shards", *BAGS, "--out", str(out), "--quiet"]) == 2
    err = one_error_line(capsys, "bag2shards")
    assert f"{out}/" in err and "cannot be written: no space left on the device" in err
    with pytest.raises(InputError, match="a conversion into it did not finish"):
        verify(out)
    subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], check=True)
    assert main(["bag2shards", *BAGS, "--out", str(out), "--quiet"]) == 0
    assert verify(out) == []


def test_training_onto_a_full_disk_ends_in_one_line_and_leaves_no_checkpoint(small_disk: Path, tmp_path: Path,
                                                                             capsys) -> None:
    shards = tmp_path / "shards"
    assert main(["bag2shards", *BAGS, "--out", str(shards), "--quiet"]) == 0
    run = small_disk / "run"
    assert main(["train", "--data", str(shards), "--out", str(run), "--quiet", "model=cdna", "preset=paper",
                 "iterations=1", "batch_size=2", "sequence_length=6", "val_batches=1"]) == 2
    assert "no space left on the device" in one_error_line(capsys, "train")
    assert RunFolder(run).latest() is None and not list((run / "checkpoints").iterdir())


@pytest.fixture
def trained(tmp_path: Path, capsys) -> tuple[Path, Path]:
    shards = tmp_path / "shards"
    assert main(["bag2shards", BAGS[0], "--out", str(shards), "--quiet"]) == 0
    capsys.readouterr()
    return shards, assets.model_path(None)


def test_every_verb_that_writes_names_the_file_and_the_cause(trained, tmp_path: Path, capsys, monkeypatch) -> None:
    shards, model = trained
    cases = {
        "bag2shards": [BAGS[1], "--out", str(tmp_path / "more"), "--quiet"],
        "train": ["--config", "cdna-small-cpu", "--data", str(shards), "--out", str(tmp_path / "run"), "--quiet",
                  "iterations=1", "batch_size=2", "val_batches=1"],
        "eval": ["--checkpoint", str(model), "--data", str(shards), "--plot", str(tmp_path / "eval.png"),
                 "--quiet"],
        "predict": ["--checkpoint", str(model), "--data", str(shards), "--out", str(tmp_path / "predicted.gif")],
        "demo": ["--out", str(tmp_path / "demo")],
    }
    for cause, code in (("no space left on the device", errno.ENOSPC), ("permission denied", errno.EACCES)):
        def refuse(source, target, code=code):
            raise OSError(code, os.strerror(code), str(target))

        with monkeypatch.context() as patch:
            patch.setattr("vidpred_ros.fileio.os.replace", refuse)
            patch.setattr("vidpred_ros.fileio.os.rename", refuse)
            for verb, argv in cases.items():
                assert main([verb, *argv]) == 2, verb
                err = one_error_line(capsys, verb)
                assert f"cannot be written: {cause}" in err and str(tmp_path) in err, err
    with pytest.raises(InputError, match="did not finish"):  # not even its marker could be written
        verify(tmp_path / "more")
    assert not (tmp_path / "eval.png").exists() and RunFolder(tmp_path / "run").latest() is None


def test_a_short_write_on_a_nearly_full_disk_is_called_a_full_disk(trained, tmp_path: Path, capsys,
                                                                   monkeypatch) -> None:
    """NumPy's short write says only how much it wrote: with little space left, the cause is named."""
    def short_write(path, array, allow_pickle=False):
        raise OSError(f"{array.nbytes} requested and {array.nbytes // 3} written")

    monkeypatch.setattr(np, "save", short_write)
    monkeypatch.setattr("vidpred_ros.fileio._free_bytes", lambda path: 900_000)
    assert main(["bag2shards", BAGS[1], "--out", str(tmp_path / "more"), "--quiet"]) == 2
    err = one_error_line(capsys, "bag2shards")
    assert "cannot be written: no space left on the device; 0.9 MiB free there" in err, err


def test_an_error_that_is_not_a_failed_write_keeps_its_own_message(tmp_path: Path) -> None:
    from vidpred_ros.fileio import atomic_directory

    def fill(staging: Path) -> None:
        raise FileNotFoundError(2, "No such file or directory", "cmake")

    with pytest.raises(FileNotFoundError, match="cmake"):
        atomic_directory(tmp_path / "built", fill)
    assert list(tmp_path.iterdir()) == []  # the staging folder is gone
