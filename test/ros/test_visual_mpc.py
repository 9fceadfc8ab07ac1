"""Predictor + planner + simulated robot as a real ROS graph (skipped where ROS 2 Jazzy is absent).

`ros2 launch vidpred_ros visual_mpc.launch.py` with a small CEM: the simulated
robot publishes its camera, poses and pixel goal, the planner plans through the
predictor's service and sends target poses, the robot tracks them, and every
node stops cleanly on SIGINT to the launch's process group.
"""

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vidpred_ros.srv", reason="vidpred_ros is not built with colcon")

from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from vidpred_ros.msg import PixelGoal  # noqa: E402

from vidpred_ros.assets import CONFIG  # noqa: E402
from vidpred_ros.topics import Topics  # noqa: E402

ROS2 = shutil.which("ros2")
pytestmark = pytest.mark.skipif(ROS2 is None, reason="the ros2 command is not on PATH")
TOPICS = Topics()


def environment() -> dict[str, str]:
    # The installed scripts run `python3` from PATH: that of this venv, as for a user who activated it.
    return {**os.environ, "ROS_DOMAIN_ID": str(20 + os.getpid() % 19), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}


def test_planner_without_a_workspace_exits_2_and_says_why() -> None:
    result = subprocess.run([ROS2, "run", "vidpred_ros", "planner"], env=environment(), capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 2
    assert "parameter workspace_low must be set" in result.stdout + result.stderr


def test_visual_mpc_launch_closes_the_loop(tmp_path: Path) -> None:
    env = environment()
    params = tmp_path / "visual_mpc.yaml"
    shipped = yaml.safe_load((CONFIG / "visual_mpc.yaml").read_text())
    shipped["planner"]["ros__parameters"].update(samples=8, iterations=1, elites=2, distinct_actions=2,
                                                 action_repeat=1, execute_steps=1)
    params.write_text(yaml.safe_dump(shipped))
    launch = subprocess.Popen([ROS2, "launch", "vidpred_ros", "visual_mpc.launch.py", f"params:={params}"], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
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
        while len(targets) < 2 and time.time() < deadline and launch.poll() is None:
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
        os.killpg(launch.pid, signal.SIGINT)
        output, _ = launch.communicate(timeout=60)
    assert "planned in" in output and "Traceback" not in output
    assert launch.returncode == 0, output[-3000:]
    assert output.count("process has finished cleanly") == 3, output[-3000:]  # robot, predictor, planner
