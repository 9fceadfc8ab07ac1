"""Predictor + planner + simulated robot as a real ROS graph.

The three nodes with a small CEM, started by `ros2 launch vidpred_ros
visual_mpc.launch.py` (where the ROS CLI is installed) or as three processes of
the installed executables with the launch file's parameters (always): the
simulated robot publishes its camera, poses and pixel goal, the planner plans
through the predictor's service and sends target poses, the robot tracks them,
and every node stops cleanly on SIGINT.
"""

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vidpred_ros.srv", reason="the interfaces are not built (colcon, or vidpred ros build)")

from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from vidpred_ros.msg import PixelGoal  # noqa: E402

from vidpred_ros.assets import CONFIG  # noqa: E402
from vidpred_ros.topics import Topics  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_processes import ROS2, node_command, process_environment, start, stop_cleanly  # noqa: E402

TOPICS = Topics()
NODES = ("sim_robot", "predictor", "planner")


def test_planner_without_a_workspace_exits_2_and_says_why() -> None:
    result = subprocess.run(node_command("planner"), env=process_environment(20), capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2
    assert "parameter workspace_low must be set" in result.stdout + result.stderr


@pytest.mark.parametrize("started_by", [
    pytest.param("launch", marks=pytest.mark.skipif(ROS2 is None, reason="`ros2 launch` is not on pip: no ros2 "
                                                                       "command on PATH")),
    "processes"])
def test_visual_mpc_closes_the_loop(tmp_path: Path, started_by: str) -> None:
    env = process_environment(50)
    params = tmp_path / "visual_mpc.yaml"
    shipped = yaml.safe_load((CONFIG / "visual_mpc.yaml").read_text())
    shipped["planner"]["ros__parameters"].update(samples=8, iterations=1, elites=2, distinct_actions=2,
                                                 action_repeat=1, execute_steps=1)
    params.write_text(yaml.safe_dump(shipped))
    if started_by == "launch":
        processes = [start([ROS2, "launch", "vidpred_ros", "visual_mpc.launch.py", f"params:={params}"], env)]
    else:  # what the launch file does: each node with the parameter file
        processes = [start([*node_command(name), "--ros-args", "--params-file", str(params)], env) for name in NODES]
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("test_watcher", context=context)
    targets, commands, goals = [], [], []
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(PoseStamped, TOPICS.target, targets.append, reliable)
    node.create_subscription(PoseStamped, TOPICS.command, commands.append, qos_profile_sensor_data)
    node.create_subscription(PixelGoal, TOPICS.goal, goals.append, reliable)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        deadline = time.time() + 150
        while len(targets) < 2 and time.time() < deadline and all(p.poll() is None for p in processes):
            time.sleep(0.2)
        assert len(targets) >= 2, "the planner never sent a target"
        def xy(msgs: list) -> np.ndarray:
            return np.array([[m.pose.position.x, m.pose.position.y] for m in list(msgs)], dtype=float).reshape(-1, 2)

        sent = xy(targets[:2])
        deadline = time.time() + 10
        tracked = False
        while not tracked and time.time() < deadline:  # the robot's commanded pose takes on a planner target
            time.sleep(0.2)
            tracked = bool((np.abs(xy(commands)[:, None] - sent[None]).max(axis=-1) < 1e-6).any())
        assert tracked, "the robot does not track the planner's targets"
        assert len(goals[-1].designated_pixels) == 2 and len(goals[-1].goal_pixels) == 2
        reset = node.create_client(Trigger, "/sim_robot/reset")
        assert reset.wait_for_service(timeout_sec=10.0)
        future = reset.call_async(Trigger.Request())
        deadline = time.time() + 30
        while not future.done() and time.time() < deadline:
            time.sleep(0.05)
        assert future.result().success and future.result().message == "scene seed 2"  # seed 1 has no clean set-up
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        output = "".join(stop_cleanly(p) for p in processes)
    assert "planned in" in output
    if started_by == "launch":
        assert output.count("process has finished cleanly") == 3, output[-3000:]  # robot, predictor, planner
