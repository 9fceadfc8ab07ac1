"""The collector and the simulated robot as processes: pushes recorded through ROS, converted, trained on.

The simulated robot stands in for a real one only through its topics: the
collector sends target poses and records what the robot publishes. The bags go
through `vidpred bag2shards` with the same robot mapping and into `vidpred train
--init`; the fine-tuned model must beat copy-last-frame on held-out pushes.
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vidpred_ros.srv", reason="the interfaces are not built (colcon, or vidpred ros build)")

from rosbags.highlevel import AnyReader

from vidpred_ros.assets import CONFIG, DEFAULT_MODEL
from vidpred_ros.collect.collector import recorded_topics
from vidpred_ros.robot.mapping import RobotMapping
from vidpred_ros.ros.processes import VIDPRED

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_processes import node_command, process_environment, start, stop_cleanly

#: Three held-out pushes: what the collector records depends on the machine's timing, and over two pushes
#: the margin over copy-last-frame at the first step ranged from 1.0 to 2.2 dB between runs (once below 0).
PUSHES, HELD_OUT = 16, 3
#: Another robot's view of the same bin: the shipped model was trained on the simulator's default camera,
#: so the robot's own pushes teach it something (on the default view it has little left to learn).
CAMERA = ["-p", "camera_eye:=[0.84, 0.06, 0.87]", "-p", "camera_target:=[0.555, 0.01, 0.0]"]


def collector_command(out: Path, *parameters: str) -> list[str]:
    return [*node_command("collector"), "--ros-args", "--params-file", str(CONFIG / "collector_sim.yaml"),
            "-p", f"output_dir:={out}", *parameters]


def vidpred(*args: str) -> dict:
    result = subprocess.run([str(VIDPRED), *args, "--json"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout)


def test_collected_pushes_fine_tune_a_model_that_beats_copying_the_last_frame(tmp_path: Path, busy_machine) -> None:
    """Collected beside the busy processes (conftest.py); converted and trained without them, as the offline
    steps run on a training machine rather than on the robot's computer."""
    env = process_environment(70)
    robot = start([*node_command("sim_robot"), "--ros-args", "-p", "seed:=2", "-p", "num_objects:=5", *CAMERA], env)
    bags = tmp_path / "bags"
    try:
        collector = start(collector_command(bags, "-p", f"episodes:={PUSHES}"), env)
        try:
            output, _ = collector.communicate(timeout=400)
        except subprocess.TimeoutExpired:
            output = stop_cleanly(collector) + "\n(timed out)"
        assert collector.returncode == 0 and f"collected {PUSHES} pushes" in output, output[-3000:]
        assert "Traceback" not in output, output[-3000:]
    finally:
        stop_cleanly(robot)
    episodes = sorted(bags.iterdir())
    assert [p.name for p in episodes] == [f"episode_{i:06d}" for i in range(PUSHES)]
    expected = recorded_topics(RobotMapping.load("sim"))
    for bag in episodes:
        with AnyReader([bag]) as reader:
            assert {c.topic: c.msgtype for c in reader.connections} == expected, bag
            events = [json.loads(reader.deserialize(raw, c.msgtype).data)
                      for c, _, raw in reader.messages([c for c in reader.connections if c.topic == "/push/event"])]
        assert [e["event"] for e in events] == ["start", "end"], (bag, events)

    busy_machine.stop()
    try:
        fine_tune_and_compare(episodes, tmp_path)
    finally:
        busy_machine.start()


def fine_tune_and_compare(episodes: list[Path], tmp_path: Path) -> None:
    train_shards, held_out = tmp_path / "train_shards", tmp_path / "held_out"
    for shards, part in ((train_shards, episodes[:-HELD_OUT]), (held_out, episodes[-HELD_OUT:])):
        report = vidpred("bag2shards", *map(str, part), "--out", str(shards), "--robot", "sim", "--quiet")
        assert len(report["converted"]) == len(part) and not report["failed"], report  # every push converts
    run = tmp_path / "run"
    # Fine-tuning: a gentle learning rate, its own predictions fed back from the start (k = 1) as at test
    # time, and validation on the untrained and the trained weights.
    vidpred("train", "--config", "cdna-small-cpu", "--data", str(train_shards), "--out", str(run),
            "--init", str(DEFAULT_MODEL), "--quiet", "iterations=200", "batch_size=4", "sequence_length=8",
            "lr=0.0001", "schedule_k=1", "val_every=200", "val_batches=15", "val_fraction=0.2",
            "checkpoint_every=200", "image_every=1000", "log_every=50")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    scalars = EventAccumulator(str(run / "tensorboard")).Reload()
    assert [event.step for event in scalars.Scalars("val/loss")] == [0, 200]

    # Model, copy-last-frame and the model it started from on every window of the held-out pushes (their first
    # windows alone are three).
    report = vidpred("eval", "--checkpoint", str(run / "checkpoints" / "step-00000200" / "model.safetensors"),
                     "--reference", str(DEFAULT_MODEL), "--data", str(held_out), "--horizon", "8", "--stride", "1",
                     "--quiet")
    group = next(iter(report["groups"].values()))
    model, copy, untrained = group["model"], group["copy"], group["reference"]
    assert all(m > c for m, c in zip(model["psnr"], copy["psnr"], strict=True)), (model, copy)
    assert all(m > c for m, c in zip(model["ssim"], copy["ssim"], strict=True)), (model, copy)
    # Fine-tuning taught it the robot's view: above the model it started from, on pushes it never saw. (The
    # validation loss on a few of the training pushes moved by -0.2 to -5.6 % between runs, once +0.4 %.)
    assert sum(model["psnr"]) > sum(untrained["psnr"]), (model, untrained)


def test_the_collector_refuses_to_move_without_a_box(tmp_path: Path) -> None:
    result = subprocess.run([*node_command("collector"), "--ros-args", "-p", f"output_dir:={tmp_path}"],
                            env=process_environment(71), capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "parameter workspace_low must be set" in result.stdout + result.stderr
    assert not any(tmp_path.iterdir())


def test_pause_holds_the_arm_resume_goes_on_and_a_restart_numbers_on(tmp_path: Path) -> None:
    """Started where episodes 0-4 lie, the collector numbers on from 5; paused, the target stops moving and no
    push is recorded; resumed, the next push goes down."""
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Bool

    from vidpred_ros.ros.runner import Spinner

    for index in range(5):
        (tmp_path / f"episode_{index:06d}").mkdir()
    env = process_environment(72)
    robot = start([*node_command("sim_robot"), "--ros-args", "-p", "seed:=2"], env)
    collector = start(collector_command(tmp_path), env)
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("test_pauser", context=context)
    targets: list[tuple[float, tuple[float, float, float]]] = []
    node.create_subscription(PoseStamped, "/gripper/target_pose",
                             lambda m: targets.append((time.monotonic(), (m.pose.position.x, m.pose.position.y,
                                                                          m.pose.position.z))), 10)
    pause = node.create_publisher(Bool, "/collector/pause", 10)
    spinner = Spinner(node)
    try:
        deadline = time.monotonic() + 120
        while len(targets) < 20 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(targets) >= 20, "no targets from the collector"
        for _ in range(3):  # the publisher's match with the collector's subscription takes a moment
            pause.publish(Bool(data=True))
            time.sleep(0.5)
        paused_at = time.monotonic()
        time.sleep(3.0)
        held = {p for t, p in targets if t > paused_at}
        assert len(held) == 1, f"the target moved while paused: {sorted(held)[:5]}"
        count = len(list(tmp_path.glob("episode_*")))
        time.sleep(2.0)
        assert len(list(tmp_path.glob("episode_*"))) == count
        pause.publish(Bool(data=False))
        resumed_at = time.monotonic()
        deadline = resumed_at + 30
        while not any(t > resumed_at and p[2] < 0.2 for t, p in targets) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert any(t > resumed_at and p[2] < 0.2 for t, p in targets), "the collector did not push again"
    finally:
        spinner.stop()
        node.destroy_node()
        rclpy.shutdown(context=context)
        output = stop_cleanly(collector)
        stop_cleanly(robot)
    assert "from episode 5" in output and "paused" in output and "resumed" in output, output[-2000:]
    assert not list(tmp_path.glob(".episode_*")), "an abandoned push left its staging folder"
