"""Conversion and shards against bad input: nothing non-finite stored, manifests validated against
their schema and the arrays' bounds, stale manifests and staging folders, content-keyed resume,
workers that die with their parent."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vidpred_ros.data.bags import ConversionOptions, read_episodes
from vidpred_ros.data.convert import BatchOptions, convert_all
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.data.shards import load_manifest, verify
from vidpred_ros.errors import InputError

OPTIONS = ConversionOptions(image_size=16)


def test_non_finite_poses_zero_quaternions_and_empty_images_are_dropped_and_counted(write_bag, tmp_path) -> None:
    bag = write_bag(bad_poses=True, empty_images=True)
    episodes, report = read_episodes(bag, OPTIONS)
    assert report.dropped_messages == {"/gripper/pose": {"not finite": 2, "not a unit quaternion": 1},
                                       "/camera/image_raw": {"no pixels": 2}}
    assert all(np.isfinite(e.states).all() and np.isfinite(e.actions).all() for e in episodes)
    convert_all([bag], tmp_path / "shards", OPTIONS, progress=False)
    json.loads((tmp_path / "shards" / "manifest.json").read_text(),
               parse_constant=lambda c: pytest.fail(f"the manifest holds {c}"))


def test_a_non_finite_number_in_a_push_event_is_refused_by_bag_and_field(write_bag, tmp_path) -> None:
    physics = [{"mass_kg": 0.1, "com_offset_m": [0.0, 0.0, 0.0]},
               {"mass_kg": 0.2, "com_offset_m": [0.01, float("nan"), 0.0]}]
    bag = write_bag("nan_event", event_fields={"physics": physics})
    with pytest.raises(InputError, match=r"nan_event, events topic '/push/event': the event received at \d+ ns "
                                         r"has physics\[1\]\.com_offset_m\[1\] = nan; its fields must be finite"):
        convert_all([bag], tmp_path / "shards", OPTIONS, progress=False)
    assert not list((tmp_path / "shards").glob("*/shard.json"))


@pytest.fixture
def shards(write_bag, tmp_path: Path) -> Path:
    out = tmp_path / "shards"
    convert_all([write_bag("a"), write_bag("b", pushes=1)], out, OPTIONS, progress=False)
    return out


def test_manifests_of_the_wrong_shape_are_refused_naming_the_field(shards: Path) -> None:
    manifest = json.loads((shards / "manifest.json").read_text())
    (shards / "manifest.json").write_text("[1]")
    with pytest.raises(InputError, match="manifest.json: 'list' is not 'vidpred-shards' version 2"):
        verify(shards)
    manifest["episodes"][1]["start"] = -50
    (shards / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match=r"episodes\[1\] spans rows \[-50, -29\) of a-"):
        ShardDataset(shards, 10)
    manifest["episodes"][1]["start"] = "x"
    (shards / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match=r"manifest.json.episodes\[1\].start must be an integer, got 'x'"):
        load_manifest(shards)


def test_verify_checks_every_array_and_every_shard_on_disk(shards: Path, write_bag) -> None:
    manifest = json.loads((shards / "manifest.json").read_text())
    name = next(iter(manifest["shards"]))
    del manifest["shards"][name]["files"][f"{name}/states.npy"]
    (shards / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="the manifest lists no states.npy"):
        verify(shards)


def edited(shards: Path, edit) -> None:
    manifest = json.loads((shards / "manifest.json").read_text())
    edit(manifest)
    (shards / "manifest.json").write_text(json.dumps(manifest))


def test_episodes_that_overlap_or_shift_and_stats_that_cannot_normalise_are_refused(shards: Path) -> None:
    first, second = json.loads((shards / "manifest.json").read_text())["episodes"][:2]
    assert first["shard"] == second["shard"]

    def overlap(m):  # the first episode reaches into the second, still inside the arrays
        m["episodes"][0]["length"] += 5
    edited(shards, overlap)
    with pytest.raises(InputError, match=r"episodes\[0\] and episodes\[1\] overlap in rows"):
        verify(shards)
    with pytest.raises(InputError, match="overlap"):
        ShardDataset(shards, 10)
    edited(shards, lambda m: m["episodes"][0].update(length=first["length"]))

    def shifted(m):  # start +5, length -5: inside its old rows, overlapping nothing
        m["episodes"][0].update(start=first["start"] + 5, length=first["length"] - 5)
    edited(shards, shifted)
    problems = verify(shards)
    assert any("its episodes" in p and "are not the manifest's" in p for p in problems), problems
    with pytest.raises(InputError, match="failed verification"):
        ShardDataset(shards, 10)
    edited(shards, lambda m: m["episodes"][0].update(start=first["start"], length=first["length"]))
    assert verify(shards) == []

    original = json.loads((shards / "manifest.json").read_text())["stats"]
    edited(shards, lambda m: m["stats"].update(state_std=[0.0] * len(original["state_std"])))
    assert any("stats.state_mean/std are not those of the shards' states" in p for p in verify(shards))
    edited(shards, lambda m: m["stats"].update(state_std=[-1.0] + original["state_std"][1:]))
    with pytest.raises(InputError, match="stats.state_std = .* is not usable"):
        ShardDataset(shards, 10)
    edited(shards, lambda m: m["stats"].update(state_std=original["state_std"],
                                               action_mean=original["action_mean"][:2]))
    with pytest.raises(InputError, match="stats.action_mean has 2 values, the layout 5"):
        load_manifest(shards)


def test_a_deleted_shard_record_or_rows_of_no_episode_are_noticed(shards: Path) -> None:
    name = json.loads((shards / "manifest.json").read_text())["episodes"][0]["shard"]
    record = (shards / name / "shard.json").read_text()
    (shards / name / "shard.json").unlink()
    with pytest.raises(InputError, match=rf"{name}/shard.json: missing \(the manifest lists the shard\)"):
        verify(shards)
    (shards / name / "shard.json").write_text(record)
    assert verify(shards) == []
    rows = np.load(shards / name / "episodes.npy")
    rows[0] = 7  # the first row now claims another episode (its file hash is rewritten to match)
    np.save(shards / name / "episodes.npy", rows)
    from vidpred_ros.fileio import sha256_file
    digest = sha256_file(shards / name / "episodes.npy")
    for path in (shards / "manifest.json", shards / name / "shard.json"):
        text = json.loads(path.read_text())
        files = text["files"] if "files" in text else text["shards"][name]["files"]
        key = "episodes.npy" if "files" in text else f"{name}/episodes.npy"
        files[key]["sha256"] = digest
        path.write_text(json.dumps(text))
    assert any("but episodes.npy puts episode 0 at rows" in p for p in verify(shards))


def corrupt_sqlite(bag: Path, topic: str, index: int, offset: int, xor: int) -> None:
    """Flip bits of one stored message of ``topic`` in place, as a bad disk would (sqlite3 keeps no CRC)."""
    import sqlite3
    with sqlite3.connect(next(bag.glob("*.db3"))) as db:
        topic_id = db.execute("SELECT id FROM topics WHERE name = ?", (topic,)).fetchone()[0]
        row, data = db.execute("SELECT id, data FROM messages WHERE topic_id = ? ORDER BY timestamp LIMIT 1 OFFSET ?",
                               (topic_id, index)).fetchone()
        data = bytearray(data)
        data[offset] ^= xor
        db.execute("UPDATE messages SET data = ? WHERE id = ?", (bytes(data), row))


def test_flipped_bits_in_a_sqlite3_bag_are_caught_where_they_are_implausible(write_bag) -> None:
    clean = write_bag("clean", storage="sqlite3")
    bag = write_bag("flipped", storage="sqlite3")
    # PoseStamped CDR: 4 encapsulation bytes, stamp (8), frame_id "base_link" (4 + 10, padded to 28), then x.
    corrupt_sqlite(bag, "/gripper/pose", 30, 28 + 7, 0x40)          # x's exponent: 0.6 -> ~1e+154
    corrupt_sqlite(bag, "/gripper/pose", 60, 4 + 3, 0x10)           # the stamp's seconds: 2^28 s later
    corrupt_sqlite(bag, "/camera/image_raw", 20, 4 + 8 + 4 + 4 + 3, 0x01)  # the image height: +2^24 rows
    episodes, report = read_episodes(bag, OPTIONS)
    assert report.dropped_messages == {
        "/gripper/pose": {"an isolated jump (a corrupt value or stamp?)": 2},
        "/camera/image_raw": {"a size that disagrees with its fields": 1}}
    reference, _ = read_episodes(clean, OPTIONS)
    assert len(episodes) == len(reference)
    for got, want in zip(episodes, reference, strict=True):  # the dropped pose is interpolated: the same data, nearly
        np.testing.assert_allclose(got.states, want.states, atol=1e-4)
    assert read_episodes(clean, OPTIONS)[1].dropped_messages == {}
    assert report.checksums is False and read_episodes(write_bag("checked"), OPTIONS)[1].checksums is True


def test_converting_a_sqlite3_bag_says_it_carries_no_checksums(write_bag, tmp_path: Path, capsys) -> None:
    from vidpred_ros.cli import main
    bag = write_bag("unchecked", storage="sqlite3")
    assert main(["bag2shards", str(bag), "--out", str(tmp_path / "shards"), "--image-size", "16", "--quiet"]) == 0
    assert f"note: 1 sqlite3 bag(s) carry no checksums ({bag})" in capsys.readouterr().err


def test_a_failing_later_bag_leaves_a_folder_refused_until_the_conversion_is_resumed(write_bag,
                                                                                     tmp_path: Path) -> None:
    good, broken = write_bag("good"), write_bag("broken")
    mcap = broken / "broken.mcap"
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    out = tmp_path / "shards"
    with pytest.raises(InputError, match="broken"):
        convert_all([good, broken], out, OPTIONS, progress=False)
    assert json.loads((out / "manifest.json").read_text())["frames"] > 0  # good's shard is kept, for the resume
    for check in (verify, load_manifest, lambda folder: ShardDataset(folder, sequence_length=4, split="all")):
        with pytest.raises(InputError, match="a conversion into it did not finish"):
            check(out)
    resumed = convert_all([good, broken], out, OPTIONS, BatchOptions(keep_going=True), progress=False)
    assert resumed.skipped == (str(good),) and str(broken) in resumed.failed
    assert verify(out) == [] and len(load_manifest(out).episodes) == 2


def test_staging_left_by_a_killed_run_is_removed(shards: Path, tmp_path: Path) -> None:
    (shards / ".a-1234.xyz.partial").mkdir()
    (shards / ".manifest.json.abc.tmp.json").write_text("{")
    convert_all([tmp_path / "a"], shards, OPTIONS, progress=False)
    assert [p.name for p in shards.iterdir() if p.name.startswith(".")] == []


def test_a_source_changed_in_place_is_converted_again(shards: Path, write_bag, tmp_path: Path) -> None:
    bag = tmp_path / "a"
    again = convert_all([bag], shards, OPTIONS, progress=False)
    assert again.skipped == (str(bag),)
    mcap = bag / "a.mcap"
    data = bytearray(mcap.read_bytes())
    data[len(data) // 2:len(data) // 2 + 4096] = bytes(4096)  # same size, 4 KB zeroed
    mcap.write_bytes(bytes(data))
    result = convert_all([bag], shards, OPTIONS, BatchOptions(keep_going=True), progress=False)
    assert result.skipped == () and str(bag) in set(result.converted) | set(result.failed)


def test_shards_keyed_by_the_older_crc32_still_load_and_are_converted_again(shards: Path, tmp_path: Path) -> None:
    for record in [shards / "manifest.json", *shards.glob("*/shard.json")]:
        text = json.loads(record.read_text())
        for source in [text["source"]] if "source" in text else [s["source"] for s in text["shards"].values()]:
            source["crc32"] = 1234
            del source["xxh3_64"]
        record.write_text(json.dumps(text))
    assert len(ShardDataset(shards, sequence_length=4)) > 0
    result = convert_all([tmp_path / "a"], shards, OPTIONS, progress=False)
    assert result.converted == (str(tmp_path / "a"),)


def test_workers_die_with_a_killed_parent(tmp_path: Path) -> None:
    # Bags that are FIFOs nobody writes: each worker blocks opening its bag, so the workers are surely alive
    # when the parent is killed, however fast conversion is.
    bags = [str(tmp_path / f"w{i}.mcap") for i in range(2)]
    for bag in bags:
        os.mkfifo(bag)
    script = ("import sys; from vidpred_ros.cli import main; "
              f"main(['bag2shards', *{bags!r}, '--out', {str(tmp_path / 'out')!r}, '--image-size', '16', "
              "'--workers', '2', '--quiet'])")
    parent = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 60
    processes: list[int] = []
    while time.time() < deadline and len(processes) < 3:  # the fork server and two workers
        time.sleep(0.2)
        processes = _descendants(parent.pid)
    assert len(processes) >= 3, f"workers did not start: {processes}"
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(_running(pid) for pid in processes):
        time.sleep(0.2)
    assert [pid for pid in processes if _running(pid)] == []


def _descendants(pid: int) -> list[int]:
    children = [int(p) for p in subprocess.run(["pgrep", "-P", str(pid)], capture_output=True,
                                               text=True).stdout.split()]
    return children + [d for child in children for d in _descendants(child)]


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False
