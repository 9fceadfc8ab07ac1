"""The predictor node for real under rclpy (skipped where ROS 2 Jazzy is not sourced).

In-process: a test node publishes a 30 Hz camera and poses, calls ~/predict with
good and bad requests, and watches the published predictions. Launch test: the
node started by `ros2 launch vidpred_ros predictor.launch.py` answers
`ros2 service call` and stops cleanly on SIGINT to its process group.
"""

import json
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

rclpy = pytest.importorskip("rclpy")
srv = pytest.importorskip("vidpred_ros.srv", reason="vidpred_ros is not built with colcon")

from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from vidpred_ros.model import ModelConfig, build_model  # noqa: E402
from vidpred_ros.model.checkpoint import save_checkpoint  # noqa: E402
from vidpred_ros.topics import Topics  # noqa: E402

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
TOPICS = Topics()


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("model") / "small.safetensors"
    save_checkpoint(path, build_model(ModelConfig.for_name("cdna", "small")))
    return path


@pytest.fixture
def ros_graph(checkpoint):
    os.environ["ROS_DOMAIN_ID"] = str(40 + os.getpid() % 100)
    context = rclpy.Context()
    rclpy.init(context=context)
    from vidpred_ros.ros.predictor_node import PredictorNode
    node = PredictorNode(context=context, parameter_overrides=[Parameter("model", value=str(checkpoint))])
    peer = rclpy.create_node("test_peer", context=context)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    executor.add_node(node)
    executor.add_node(peer)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield node, peer
    executor.shutdown()
    node.destroy_node()
    peer.destroy_node()
    rclpy.shutdown(context=context)


def image_msg(t_ns: int, value: int) -> Image:
    msg = Image()
    msg.header.stamp.sec, msg.header.stamp.nanosec = t_ns // 10**9, t_ns % 10**9
    msg.height, msg.width, msg.encoding, msg.step = 64, 80, "bgr8", 80 * 3 + 4
    rows = np.zeros((64, 80 * 3 + 4), dtype=np.uint8)
    rows[:, :240] = value
    msg.data = rows.tobytes()
    return msg


def pose_msg(t_ns: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = t_ns // 10**9, t_ns % 10**9
    msg.pose.position.x, msg.pose.orientation.x = 0.5, 1.0
    return msg


def call(peer, request, timeout: float = 60.0):
    client = peer.create_client(srv.PredictActions, TOPICS.predict)
    assert client.wait_for_service(timeout_sec=20.0)
    future = client.call_async(request)
    deadline = time.time() + timeout
    while not future.done() and time.time() < deadline:
        time.sleep(0.02)
    assert future.done(), "no answer"
    return future.result()


def test_publishes_images_and_poses_calls_the_service_and_watches_topics(ros_graph) -> None:
    node, peer = ros_graph
    images = peer.create_publisher(Image, TOPICS.image, qos_profile_sensor_data)
    poses = peer.create_publisher(PoseStamped, TOPICS.pose, 10)
    commands = peer.create_publisher(PoseStamped, TOPICS.command, 10)
    mosaics = []
    peer.create_subscription(Image, "/predictor/prediction/mosaic", mosaics.append, 10)
    frames_seen = []
    peer.create_subscription(Image, "/predictor/prediction/frames", frames_seen.append, 10)

    # The node's defaults are the package's topic names, the ones the launch files remap.
    for topic in (TOPICS.image, TOPICS.pose, TOPICS.command):
        assert [i.node_name for i in peer.get_subscriptions_info_by_topic(topic)] == ["predictor"], topic
    # Parameters carry the options' help and bounds, and are read-only (a later set would change nothing).
    described = node.describe_parameter("max_candidate_steps")
    assert described.read_only and described.integer_range[0].from_value == 1
    assert "num_candidates x horizon" in described.description

    empty = srv.PredictActions.Request()
    empty.actions, empty.num_candidates, empty.horizon = [0.0] * 5, 1, 1
    answer = call(peer, empty)
    assert not answer.success and "no context yet" in answer.message

    start = node.get_clock().now().nanoseconds
    for k in range(20):  # a 30 Hz camera, measured and commanded poses, stamped with the node's clock
        t = start + k * 33_333_333
        images.publish(image_msg(t, 10 * k))
        poses.publish(pose_msg(t))
        commands.publish(pose_msg(t))
        time.sleep(0.033)

    request = srv.PredictActions.Request()
    n, horizon = 3, 4
    request.actions = np.random.default_rng(0).normal(size=n * horizon * 5).astype(np.float32).tolist()
    request.num_candidates, request.horizon = n, horizon
    request.return_frames = request.return_masks = request.publish = True
    answer = call(peer, request)
    assert answer.success, answer.message
    assert answer.image_size == 64 and answer.num_masks == 12 and answer.state_dim == 5
    assert len(answer.frames) == n * horizon * 64 * 64 * 3
    assert len(answer.masks) == n * horizon * 12 * 64 * 64 and len(answer.states) == n * horizon * 5
    assert 0 < answer.model_seconds <= answer.total_seconds
    deadline = time.time() + 10
    while (not mosaics or len(frames_seen) < horizon) and time.time() < deadline:
        time.sleep(0.05)
    assert mosaics and mosaics[0].width == 64 * horizon and mosaics[0].height == 128
    assert len(frames_seen) == horizon and frames_seen[0].encoding == "rgb8"

    # A planner's request: a goal, costs back, no frames.
    scored = srv.PredictActions.Request()
    scored.actions, scored.num_candidates, scored.horizon = request.actions, n, horizon
    scored.designated_pixels, scored.goal_pixels = [30.0, 20.0], [40.0, 30.0]  # camera pixels of the 60x48 image
    scored.return_step_costs = True
    answer = call(peer, scored)
    assert answer.success, answer.message
    assert len(answer.frames) == 0 and len(answer.masks) == 0
    assert len(answer.costs) == n and answer.best_candidate == int(np.argmin(answer.costs))
    assert len(answer.step_costs) == n * horizon and answer.num_designated == 1
    positions = np.asarray(answer.pixel_positions).reshape(n, horizon, 1, 2)
    assert np.all(np.abs(positions[:, 0, 0] - [30.0, 20.0]) < 8.0)  # one step moves the map only a little
    goal_image = srv.PredictActions.Request()
    goal_image.actions, goal_image.num_candidates, goal_image.horizon = request.actions, n, horizon
    goal_image.goal_image = image_msg(start, 100)
    answer = call(peer, goal_image)
    assert answer.success and len(answer.costs) == n and len(answer.pixel_positions) == 0
    scored.designated_pixels = [30.0]
    answer = call(peer, scored)
    assert not answer.success and "designated_pixels has 1 values" in answer.message

    bad = srv.PredictActions.Request()
    bad.actions, bad.num_candidates, bad.horizon = [0.0] * 7, 1, 1
    answer = call(peer, bad)
    assert not answer.success and "actions has 7 values" in answer.message
    bad.actions = [float("nan")] + [0.0] * 4
    assert "must be finite" in call(peer, bad).message
    assert call(peer, request).success  # the node stayed up


ROS2 = shutil.which("ros2")


@pytest.mark.skipif(ROS2 is None, reason="the ros2 command is not on PATH")
def test_ros2_launch_and_service_call(tmp_path: Path, checkpoint: Path) -> None:
    # The installed scripts run `python3` from PATH: that of this venv, as for a user who activated it.
    env = {**os.environ, "ROS_DOMAIN_ID": str(140 + os.getpid() % 90),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    params = tmp_path / "predictor.yaml"
    params.write_text(f"predictor:\n  ros__parameters:\n    model: {checkpoint}\n    chunk_size: 64\n")
    launch = subprocess.Popen([ROS2, "launch", "vidpred_ros", "predictor.launch.py", f"params:={params}"], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        answer = None
        for _ in range(5):
            result = subprocess.run([ROS2, "service", "call", "/predictor/predict", "vidpred_ros/srv/PredictActions",
                                     "{actions: [0.5, 0.0, 0.1, 1.5, 0.0], num_candidates: 1, horizon: 1}"],
                                    env=env, capture_output=True, text=True, timeout=120)
            if "response:" in result.stdout:
                answer = result.stdout
                break
            time.sleep(1.0)
        assert answer is not None, "the launched node never answered"
        assert "success=False" in answer and "no context yet" in answer  # no camera in this graph
    finally:
        os.killpg(launch.pid, signal.SIGINT)
        output, _ = launch.communicate(timeout=30)
    assert "Traceback" not in output
    assert launch.returncode == 0, output[-2000:]


@pytest.mark.skipif(ROS2 is None, reason="the ros2 command is not on PATH")
def test_bad_parameters_exit_2_with_a_fatal_line_and_set_parameters_is_refused(checkpoint: Path) -> None:
    env = {**os.environ, "ROS_DOMAIN_ID": str(150 + os.getpid() % 50),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    for argument, message in (("device:=cuda9", "device 'cuda9'"),
                              ("chunk_size:=-5", "parameter chunk_size: Invalid parameter value (-5)"),
                              ("robot:=forklift", "no shipped robots config 'forklift'")):
        result = subprocess.run([ROS2, "run", "vidpred_ros", "predictor", "--ros-args", "-p", argument], env=env,
                                capture_output=True, text=True, timeout=120)
        output = result.stdout + result.stderr
        assert result.returncode == 2 and "[FATAL]" in output and message in output, output[-1500:]
        assert "Traceback" not in output


def test_parameters_cannot_be_changed_at_run_time(ros_graph) -> None:
    node, _ = ros_graph
    result = node.set_parameters([Parameter("max_candidate_steps", value=5)])[0]
    assert not result.successful and "read-only" in result.reason
    assert node.get_parameter("max_candidate_steps").value == 20000


@pytest.mark.skipif(ROS2 is None, reason="the ros2 command is not on PATH")
def test_soak_sensors_keep_up_while_rollouts_run_and_ctrl_c_is_clean(tmp_path: Path, checkpoint: Path) -> None:
    """A 30 Hz camera and poses while back-to-back requests run: no stale context, then a quiet Ctrl-C."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(200 + os.getpid() % 30),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    node = subprocess.Popen([ROS2, "run", "vidpred_ros", "predictor", "--ros-args", "-p", f"model:={checkpoint}",
                             "-p", "chunk_size:=64"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        bench = subprocess.run([ROS2, "run", "vidpred_ros", "bench_service", "--candidates", "50", "--horizon", "10",
                                "--soak", "15"], env=env, capture_output=True, text=True, timeout=240)
        assert bench.returncode == 0, bench.stderr[-2000:]
        result = json.loads(bench.stdout[bench.stdout.index("{"):])["results"][0]
        assert result["calls"] >= 3 and result["failures"] == 0, result
        assert result["context_age_s_max"] < 0.2, result
    finally:
        os.killpg(node.pid, signal.SIGINT)
        output, _ = node.communicate(timeout=30)
    assert node.returncode == 0 and "never retrieved" not in output and "Traceback" not in output, output[-2000:]
