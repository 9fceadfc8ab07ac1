"""The predictor node for real under rclpy: Jazzy from pip (`vidpred ros build`) or an installed ROS 2.

In-process: a test node publishes a 30 Hz camera and poses, calls ~/predict with
good and bad requests, and watches the published predictions and /diagnostics.
As processes: the installed executable (`ros2 run vidpred_ros predictor`, or
`vidpred ros run predictor` without the ROS CLI) serves a separate client and a
separate 640x480 camera, reliable and best effort, refuses bad parameters, and
stops cleanly on SIGINT. Launch test: the node started by `ros2 launch` answers
`ros2 service call` (the CLI is not on pip, so that one skips without it).
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
srv = pytest.importorskip("vidpred_ros.srv", reason="the interfaces are not built (colcon, or vidpred ros build)")

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from vidpred_ros import assets
from vidpred_ros.model import ModelConfig, build_model
from vidpred_ros.model.checkpoint import save_checkpoint
from vidpred_ros.topics import Topics

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_nodes import served
from ros_processes import ROS2, node_command, process_environment, start, stop_cleanly

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
TOPICS = Topics()

@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("model") / "small.safetensors"
    save_checkpoint(path, build_model(ModelConfig.for_name("cdna", "small")))
    return path


@pytest.fixture
def ros_graph(checkpoint, request):
    with served(checkpoint, getattr(request, "param", [])) as graph:
        yield graph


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
    msg.pose.position.x, msg.pose.orientation.x, msg.pose.orientation.w = 0.5, 1.0, 0.0  # pointing down
    return msg


class Camera:
    """A 30 Hz camera with measured and commanded poses, stamped with the node's clock, in a thread for as long
    as the test runs (a context must stay fresh however long the calls take on a busy machine)."""

    def __init__(self, node, peer, reliability=ReliabilityPolicy.BEST_EFFORT):
        self.node, self.stop = node, threading.Event()
        self.images = peer.create_publisher(Image, TOPICS.image, QoSProfile(depth=5, reliability=reliability))
        self.poses = peer.create_publisher(PoseStamped, TOPICS.pose, 10)
        self.commands = peer.create_publisher(PoseStamped, TOPICS.command, 10)
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.frames = 0

    def run(self) -> None:
        due = time.monotonic()
        while not self.stop.is_set():
            t = self.node.get_clock().now().nanoseconds
            self.images.publish(image_msg(t, (10 * self.frames) % 256))
            self.poses.publish(pose_msg(t))
            self.commands.publish(pose_msg(t))
            self.frames += 1
            # On a frame clock, as a camera's: on a busy machine a late frame does not put the next one off
            # (waiting a period after each publish ran it at 28.7 Hz beside a busy loop per core and two trainings).
            due += 1 / 30
            self.stop.wait(max(0.0, due - time.monotonic()))

    def __enter__(self) -> "Camera":
        self.thread.start()
        return self

    def __exit__(self, *_) -> None:
        self.stop.set()
        self.thread.join()


def wait_until(condition, seconds: float = 30.0) -> bool:
    deadline = time.time() + seconds
    while not condition() and time.time() < deadline:
        time.sleep(0.05)
    return bool(condition())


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
    camera = Camera(node, peer)
    # The node's defaults are the package's topic names, the ones the launch files remap.
    for topic in (TOPICS.image, TOPICS.pose, TOPICS.command):
        assert [i.node_name for i in peer.get_subscriptions_info_by_topic(topic)] == ["predictor"], topic
    # Parameters carry the options' help and bounds, and are read-only (a later set would change nothing).
    described = node.describe_parameter("max_candidate_steps")
    assert described.read_only and described.additional_constraints == "at least 1" and not described.integer_range
    assert "num_candidates x num_samples x horizon" in described.description

    empty = srv.PredictActions.Request()
    empty.actions, empty.num_candidates, empty.horizon = [0.0] * 5, 1, 1
    answer = call(peer, empty)
    assert not answer.success and "no context yet" in answer.message

    with camera:
        check_answers(node, peer)


def check_answers(node, peer) -> None:
    """The predictions, costs and refusals of a node whose camera runs."""
    empty = srv.PredictActions.Request()
    empty.actions, empty.num_candidates, empty.horizon = [0.0] * 5, 1, 1
    assert wait_until(lambda: call(peer, empty).success), call(peer, empty).message
    mosaics, frames_seen = [], []
    peer.create_subscription(Image, "/predictor/prediction/mosaic", mosaics.append, 10)
    peer.create_subscription(Image, "/predictor/prediction/frames", frames_seen.append, 10)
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
    assert wait_until(lambda: mosaics and len(frames_seen) >= horizon)
    assert mosaics[0].width == 64 * horizon and mosaics[0].height == 128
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
    goal_image.goal_image = image_msg(0, 100)
    answer = call(peer, goal_image)
    assert answer.success and len(answer.costs) == n and len(answer.pixel_positions) == 0
    scored.designated_pixels = [30.0]
    answer = call(peer, scored)
    assert not answer.success and "designated_pixels has 1 values" in answer.message
    # A planner asks first what its request would take: the node's estimate and budget, nothing imagined.
    estimate = srv.PredictActions.Request()
    estimate.num_candidates, estimate.horizon, estimate.estimate_only = 100, 8, True
    estimate.designated_pixels, estimate.goal_pixels = [30.0, 20.0], [40.0, 30.0]
    answer = call(peer, estimate)
    assert answer.success and answer.estimated_seconds > 0 and answer.max_request_seconds == 30.0
    assert len(answer.states) == 0 and len(answer.costs) == 0
    cheaper = srv.PredictActions.Request()
    cheaper.num_candidates, cheaper.horizon, cheaper.estimate_only = 10, 8, True
    assert 0 < call(peer, cheaper).estimated_seconds < answer.estimated_seconds

    bad = srv.PredictActions.Request()
    bad.actions, bad.num_candidates, bad.horizon = [0.0] * 7, 1, 1
    answer = call(peer, bad)
    assert not answer.success and "actions has 7 values" in answer.message
    bad.actions = [float("nan")] + [0.0] * 4
    assert "must be finite" in call(peer, bad).message
    assert call(peer, request).success  # the node stayed up


@pytest.mark.skipif(ROS2 is None, reason="`ros2 launch` and `ros2 service call` are not on pip: no ros2 command "
                                          "on PATH")
def test_ros2_launch_and_service_call(tmp_path: Path, checkpoint: Path) -> None:
    env = process_environment(140)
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


def test_bad_parameters_exit_2_with_a_fatal_line() -> None:
    """The four nodes start at once: each exits before it joins the graph, so they cannot meet."""
    env = process_environment(170)
    cases = (("device:=cuda9", "device 'cuda9'"),
             ("chunk_size:=-5", "parameter chunk_size must be at least 1, got -5"),
             ("camera_reliability:=loud", "camera_reliability must be one of"),
             ("robot:=forklift", "no shipped robots config 'forklift'"))
    nodes = [subprocess.Popen([*node_command("predictor"), "--ros-args", "-p", argument], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for argument, _ in cases]
    try:
        for node, (_, message) in zip(nodes, cases, strict=True):
            output, _ = node.communicate(timeout=120)
            assert node.returncode == 2 and "[FATAL]" in output and message in output, output[-1500:]
            assert "Traceback" not in output
    finally:  # a node that did not exit must not outlive the test
        for node in nodes:
            if node.poll() is None:
                node.kill()
                node.wait()


def test_a_bad_request_gets_its_own_error_whatever_the_sensors_do(ros_graph) -> None:
    """No camera ever: each bad request is named for what is wrong with it, not for the missing context."""
    _, peer = ros_graph
    cases = (([0.0] * 7, [], "actions has 7 values"), ([float("nan")] + [0.0] * 4, [], "must be finite"),
             ([0.0] * 5, [30.0], "designated_pixels has 1 values"))
    for actions, designated, message in cases:
        request = srv.PredictActions.Request()
        request.actions, request.num_candidates, request.horizon = actions, 1, 1
        request.designated_pixels, request.goal_pixels = designated, designated
        answer = call(peer, request)
        assert not answer.success and message in answer.message, answer.message
    node = ros_graph[0]
    explicit = srv.PredictActions.Request()
    explicit.actions, explicit.num_candidates, explicit.horizon = [0.0] * 5, 1, 1
    for index in range(node.core.config.context_frames):
        image = Image(height=64, width=64, encoding="rgb8", step=64 * 3, data=bytes(64 * 64 * 3))
        pose = PoseStamped()
        pose.pose.orientation.x, pose.pose.orientation.w = (1e300, 0.0) if index == 1 else (1.0, 0.0)
        explicit.context_images.append(image)
        explicit.context_poses.append(pose)
    answer = call(peer, explicit)  # a quaternion whose norm overflows: named, not read as a pitch
    assert not answer.success and answer.message.startswith("context_poses[1].pose.orientation = [1e+300"), \
        answer.message
    good = srv.PredictActions.Request()
    good.actions, good.num_candidates, good.horizon = [0.0] * 5, 1, 1
    answer = call(peer, good)
    assert not answer.success and "no context yet" in answer.message and "images/s received" in answer.message


def test_a_stochastic_model_answers_samples_and_their_costs(tmp_path: Path) -> None:
    """Samples through the service: N x S rows, each sample's cost, and the candidate's over them."""
    stochastic = tmp_path / "sv2p.safetensors"
    save_checkpoint(stochastic, build_model(ModelConfig.for_name("cdna-sv2p", "small")))
    with served(stochastic) as (node, peer):
        request = srv.PredictActions.Request()
        request.actions, request.num_candidates, request.horizon = [0.5, 0.0, 0.2, 0.0, 0.0] * 2 * 3, 2, 3
        now = node.get_clock().now().nanoseconds
        for k in range(node.core.config.context_frames):  # 100 ms apart, the newest now
            image = Image(height=64, width=64, encoding="rgb8", step=64 * 3, data=bytes(range(192)) * 64)
            stamp = now - (node.core.config.context_frames - 1 - k) * 10**8
            image.header.stamp.sec, image.header.stamp.nanosec = stamp // 10**9, stamp % 10**9
            pose = PoseStamped()
            pose.header.stamp = image.header.stamp
            pose.pose.position.x, pose.pose.orientation.x, pose.pose.orientation.w = 0.5, 1.0, 0.0
            request.context_images.append(image)
            request.context_poses.append(pose)
        request.designated_pixels, request.goal_pixels = [32.0, 32.0], [10.0, 10.0]
        request.num_samples, request.worst_fraction, request.return_frames = 4, 0.5, True
        answer = call(peer, request)
        assert answer.success, answer.message
        assert answer.num_samples == 4 and len(answer.frames) == 2 * 4 * 3 * 64 * 64 * 3
        assert len(answer.states) == 2 * 4 * 3 * 5 and len(answer.sample_costs) == 8 and len(answer.costs) == 2
        per_sample = np.asarray(answer.sample_costs).reshape(2, 4)
        np.testing.assert_allclose(answer.costs, np.sort(per_sample, axis=1)[:, 2:].mean(axis=1), rtol=1e-5)
        frames = np.frombuffer(bytes(answer.frames), np.uint8).reshape(2, 4, 3, 64, 64, 3)
        assert (frames[0, 0] != frames[0, 1]).any()
        request.num_samples = 0  # the default: one future
        assert call(peer, request).num_samples == 1


def test_diagnostics_and_a_camera_subscription_that_follows_its_publisher(ros_graph) -> None:
    node, peer = ros_graph
    statuses = []
    peer.create_subscription(DiagnosticArray, "/diagnostics", statuses.append, 10)
    assert node.camera.describe() == "best effort"  # no publisher yet: hears any
    peer.create_publisher(Image, TOPICS.image, QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
    assert wait_until(lambda: node.camera.describe() == "reliable")  # rechecked every second

    def values(status) -> dict[str, str]:
        return {v.key: v.value for v in status.values}

    def healthy() -> bool:  # the rates' 2 s window full of a 30 Hz camera, a context formed
        if not statuses:  # the first report comes a second after start-up, later on a busy machine
            return False
        last = values(statuses[-1].status[0])
        return statuses[-1].status[0].level == bytes([0]) and 20 < float(last.get("camera received Hz", 0)) < 40 \
            and last.get("context") == "ok"

    with Camera(node, peer, ReliabilityPolicy.RELIABLE):
        assert wait_until(healthy), [(s.status[0].message, values(s.status[0])) for s in statuses[-3:]]
    status = statuses[-1].status[0]
    values = values(status)
    assert status.name == "/predictor: prediction service"
    assert 25 < float(values["camera stamped Hz"]) < 35, values
    assert float(values["/gripper/pose received Hz"]) > 10 and values["camera subscription"] == "reliable"
    assert float(values["context age s"]) < 1.0 and float(values["sync error ms"]) <= 30
    assert values["model"].startswith("cdna/small") and values["device"] == "cpu"


@pytest.mark.parametrize("ros_graph", [[Parameter("camera_reliability", value="best_effort")]], indirect=True)
def test_a_forced_camera_reliability_stays(ros_graph) -> None:
    node, peer = ros_graph
    peer.create_publisher(Image, TOPICS.image, QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
    time.sleep(2.5)
    assert node.camera.describe() == "best effort"


def test_parameters_cannot_be_changed_at_run_time(ros_graph) -> None:
    node, _ = ros_graph
    result = node.set_parameters([Parameter("max_candidate_steps", value=5)])[0]
    assert not result.successful and "read-only" in result.reason
    assert node.get_parameter("max_candidate_steps").value == 20000


def start_predictor(checkpoint: Path, env: dict[str, str], *parameters: str) -> subprocess.Popen:
    arguments = ["-p", f"model:={checkpoint}", *(a for p in parameters for a in ("-p", p))]
    return start([*node_command("predictor"), "--ros-args", *arguments], env)


def bench(env: dict[str, str], *arguments: str) -> dict:
    """bench_service, the camera and client in a process of their own; its one result."""
    run = subprocess.run([*node_command("bench_service"), *arguments], env=env, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout[run.stdout.index("{"):])["results"][0]


def test_soak_sensors_keep_up_while_rollouts_run_and_ctrl_c_is_clean(checkpoint: Path) -> None:
    """A 30 Hz 640x480 camera and poses while a planner's requests (100 x 8) run back to back, beside a busy
    process per core (the fixture's): at least 90 % of the frames arrive in every second, no second goes
    without a context, no call is refused; then a quiet Ctrl-C."""
    env = process_environment(200)
    node = start_predictor(checkpoint, env)
    try:
        result = bench(env, "--candidates", "100", "--horizon", "8", "--soak", "15")
        assert result["calls"] >= 2 and result["failures"] == 0, result
        shown = str({k: result[k] for k in ("camera_received_hz", "camera_stamped_hz_min", "call_s_median")})
        assert result["received_share_min"] >= 0.9 and result["seconds_without_a_context"] == 0, shown
        assert result["context_age_s_max"] < 0.2, result
    finally:
        stop_cleanly(node)


def test_a_640x480_camera_in_another_process_reliable_and_best_effort(checkpoint: Path) -> None:
    """Jazzy's default middleware, a separate-process 30 Hz rgb8 camera: 40 calls back to back each way.

    Reliable, the node subscribes reliable and answers (nearly) every call. Best
    effort, Fast DDS loses most 640x480 frames on the way (docs/ros.md): the node
    answers what it can, and every refusal says how many images arrive of the
    camera's rate.
    """
    env = process_environment(100)
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    env.pop("RMW_IMPLEMENTATION", None)
    node = start_predictor(checkpoint, env)
    try:
        calls = ("--candidates", "1", "--horizon", "10", "--calls", "40", "--camera-size", "640x480",
                 "--camera-profile=")  # Fast DDS's defaults
        reliable = bench(env, *calls, "--camera-reliability", "reliable")
        assert reliable["predictor_diagnostics"]["camera subscription"] == "reliable", reliable
        assert reliable["answered"] >= 38, reliable
        best_effort = bench(env, *calls, "--camera-reliability", "best_effort")
        assert best_effort["predictor_diagnostics"]["camera subscription"] == "best effort", best_effort
        assert best_effort["answered"] >= 38 or all("images/s received" in m for m in best_effort["refusals"]), \
            sorted({m[-160:] for m in best_effort["refusals"]})
        # The shipped Fast DDS profile, given to the camera's process: best effort arrives whole.
        large = bench(env, *calls[:-1], "--camera-reliability", "best_effort",
                      f"--camera-profile={assets.CONFIG / 'fastdds_large_images.xml'}")
        assert large["answered"] >= 38, large
        assert float(large["predictor_diagnostics"]["camera received Hz"]) >= 25, large
    finally:
        output = stop_cleanly(node)
    assert "offer reliable; subscribed reliable" in output and "subscribed best effort" in output, output[-2000:]
