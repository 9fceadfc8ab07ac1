"""Predictor + planner + simulated robot as a real ROS graph, on a busy machine.

The three nodes with the shipped parameters, started by `ros2 launch vidpred_ros
visual_mpc.launch.py` (where the ROS CLI is installed) or as three processes of
the installed executables with the launch file's parameters (always): the
simulated robot publishes its camera, poses and pixel goal, the planner plans
through the predictor's service and sends target poses, the robot tracks them
and the object moves towards its goal; every node stops cleanly on SIGINT.
"""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vidpred_ros.srv", reason="the interfaces are not built (colcon, or vidpred ros build)")

from std_srvs.srv import Trigger

from vidpred_ros.assets import CONFIG
from vidpred_ros.ros.bench_mpc import GraphWatch, graph_commands
from vidpred_ros.ros.runner import Spinner
from vidpred_ros.sim.task import first_usable_task

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_processes import ROS2, node_command, process_environment, start, stop_cleanly

#: The scene: one the shipped model solves in plan-demo (docs/shipped-model.md), so that the test measures the
#: system under load rather than the model on its hardest scene (seed 0, where three objects jam and a push
#: can fling one away, ends 4.4 cm off in plan-demo too).
SEED = 4



def test_planner_without_a_workspace_exits_2_and_says_why() -> None:
    result = subprocess.run(node_command("planner"), env=process_environment(20), capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2
    assert "parameter workspace_low must be set" in result.stdout + result.stderr


@pytest.mark.parametrize("started_by", [
    pytest.param("launch", marks=pytest.mark.skipif(ROS2 is None, reason="`ros2 launch` is not on pip: no ros2 "
                                                                       "command on PATH")),
    "processes"])
def test_visual_mpc_plans_with_the_shipped_parameters_on_a_busy_machine(started_by: str) -> None:
    """The shipped parameters, beside a busy process per core: within 4 minutes at least 3 plans are executed
    and the object comes at least 40 % of its distance closer to its goal."""
    env = process_environment(50)
    processes = [start(command, env) for command in graph_commands(CONFIG / "visual_mpc.yaml", SEED,
                                                                     started_by == "launch")]
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("test_watcher", context=context)
    watch = GraphWatch(node)
    spinner = Spinner(node)
    try:
        deadline = time.time() + 240
        while not (watch.plans() >= 3 and watch.closer() >= 0.4) and time.time() < deadline \
                and all(p.poll() is None for p in processes):
            time.sleep(0.5)
        report = watch.report()
        shown = {k: v for k, v in report.items() if k not in ("predictor", "predictor_calls_model_s")}
        assert report["plans"] >= 3 and watch.closer() >= 0.4, shown
        assert report["targets_sent"] >= 2 * report["plans"] - 1  # execute_steps of each plan
        reset = node.create_client(Trigger, "/sim_robot/reset")
        assert reset.wait_for_service(timeout_sec=10.0)
        future = reset.call_async(Trigger.Request())
        deadline = time.time() + 30
        while not future.done() and time.time() < deadline:
            time.sleep(0.05)
        task = first_usable_task(SEED + 1)  # the next usable scene
        task.close()
        assert future.result().success and future.result().message == f"scene seed {task.seed}"
    finally:
        spinner.stop()
        node.destroy_node()
        rclpy.shutdown(context=context)
        output = "".join(stop_cleanly(p) for p in processes)
    assert "planned in" in output and "no plan: stopped" not in output
    if started_by == "launch":
        assert output.count("process has finished cleanly") == 3, output[-3000:]  # robot, predictor, planner
