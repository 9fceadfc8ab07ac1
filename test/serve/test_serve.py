"""The node's ROS-free core: context at the training rate, validation, chunked batched rollout, the .srv."""

from pathlib import Path

import numpy as np
import pytest
import torch
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from vidpred_ros.errors import InputError
from vidpred_ros.model import ModelConfig, build_model
from vidpred_ros.robot.mapping import CameraSpec, RobotMapping, StreamSpec
from vidpred_ros.robot.messages import pose_to_arrays, stamp_to_ns
from vidpred_ros.robot.tracks import Window
from vidpred_ros.serve.context import Context, ContextBuffer, RateMeter
from vidpred_ros.serve.core import PredictorCore, PredictRequest, ServeOptions

MS = 1_000_000
ROOT = Path(__file__).resolve().parents[2]


SIM = RobotMapping.load("sim")
NEXT_STATE = RobotMapping(CameraSpec(SIM.camera.topic), SIM.state, StreamSpec("next_state"))
DOWN = np.array([1.0, 0.0, 0.0, 0.0])


def buffer_with(camera_hz: float = 30.0, seconds: float = 1.0, commands: bool = True, mapping=SIM,
                pose_gap: tuple[float, float] | None = None,
                camera_gap: tuple[float, float] | None = None) -> ContextBuffer:
    buffer = ContextBuffer(mapping, context_frames=3, image_size=16, period_ns=100 * MS,
                           window=Window(20 * MS, 200 * MS))
    for k in range(int(seconds * camera_hz) + 1):
        t = round(k * 1e9 / camera_hz)
        if camera_gap is None or not camera_gap[0] <= t / 1e9 <= camera_gap[1]:
            buffer.add_image(t, np.full((24, 30, 3), k % 256, dtype=np.uint8))
    for k in range(int(seconds * 50) + 1):
        if pose_gap is None or not pose_gap[0] <= k * 0.02 <= pose_gap[1]:
            buffer.streams.add_pose(SIM.state.topic, k * 20 * MS, np.array([k * 0.02, 0, 0]), DOWN)
        if commands:
            buffer.streams.add_pose(SIM.action.topic, k * 20 * MS, np.array([k * 0.02 + 1, 0, 0]), DOWN)
    return buffer


def test_30hz_camera_gives_context_frames_100ms_apart() -> None:
    context = buffer_with().context(now_ns=1000 * MS, max_age_ns=500 * MS)
    assert context.frames.shape == (3, 16, 16, 3) and context.stamp_ns == 1000 * MS
    assert list(context.frames[:, 0, 0, 0]) == [24, 27, 30]  # images k = 24, 27, 30 of 30 Hz: 0.8, 0.9, 1.0 s
    np.testing.assert_allclose(context.states[:, 0], [0.8, 0.9, 1.0], atol=1e-6)
    np.testing.assert_allclose(context.actions[:, 0], [1.8, 1.9], atol=1e-6)  # commanded poses at 0.8, 0.9 s
    late = buffer_with()
    late.add_image(1033 * MS, np.zeros((24, 30, 3), dtype=np.uint8))  # its pose has not arrived yet
    assert late.context(now_ns=1040 * MS, max_age_ns=500 * MS).stamp_ns == 1000 * MS
    derived = buffer_with(commands=False, mapping=NEXT_STATE).context(now_ns=1000 * MS, max_age_ns=500 * MS)
    np.testing.assert_allclose(derived.actions[:, 0], [0.9, 1.0], atol=1e-6)  # the next measured state


def test_short_gaps_are_bridged_and_long_ones_named() -> None:
    # 75 ms without a pose around 0.9 s: interpolated, exactly (the poses move linearly).
    context = buffer_with(pose_gap=(0.86, 0.94)).context(now_ns=1000 * MS, max_age_ns=500 * MS)
    np.testing.assert_allclose(context.states[:, 0], [0.8, 0.9, 1.0], atol=1e-6)
    # A camera frame missing near a grid time: the newest image that gives a whole context is used.
    context = buffer_with(camera_gap=(0.88, 0.92)).context(now_ns=1000 * MS, max_age_ns=500 * MS)
    assert context.stamp_ns < 1000 * MS and context.sync_error_ms <= 20
    with pytest.raises(InputError, match=r"no state \(/gripper/pose\) at context time\(s\) .*a gap longer than 200"):
        buffer_with(pose_gap=(0.5, 1.0), seconds=1.0).context(now_ns=1000 * MS, max_age_ns=500 * MS)


def test_context_errors_name_the_problem() -> None:
    with pytest.raises(InputError, match="no context yet: received 0 image"):
        ContextBuffer(SIM, 2, 16, 100 * MS, Window(20 * MS, 200 * MS)).context(0, 10**9)
    sloppy = ContextBuffer(SIM, 2, 16, 100 * MS, Window(20 * MS, 200 * MS))
    sloppy.streams.add_pose(SIM.state.topic, 0, np.zeros(3), np.array([1.0, 0.0, 0.0, 1.0]))
    with pytest.raises(InputError, match=r"0 state message\(s\) \(/gripper/pose\), left out /gripper/pose: 1 not a "
                                         r"unit quaternion"):
        sloppy.context(0, 10**9)
    with pytest.raises(InputError, match="context is stale: the newest image is 2.00 s old"):
        buffer_with().context(now_ns=3000 * MS, max_age_ns=500 * MS)
    slow = buffer_with(camera_hz=4.0)
    with pytest.raises(InputError, match="no image within 20 ms of context time"):
        slow.context(now_ns=1000 * MS, max_age_ns=500 * MS)
    with pytest.raises(InputError, match=r"no action \(/gripper/commanded_pose\)"):
        buffer_with(commands=False).context(now_ns=1000 * MS, max_age_ns=500 * MS)


def lossy_buffer(kept_hz: float, seed: int = 0, seconds: float = 3.0) -> ContextBuffer:
    """A 30 Hz camera of which a random ``kept_hz`` per second arrive (stamped at 30 Hz, received 5 ms later)."""
    rng = np.random.default_rng(seed)
    buffer = ContextBuffer(SIM, context_frames=2, image_size=16, period_ns=100 * MS, window=Window(30 * MS, 200 * MS))
    for k in range(int(seconds * 30) + 1):
        t = round(k * 1e9 / 30)
        if rng.random() < kept_hz / 30:
            buffer.add_image(t, np.full((24, 30, 3), k % 256, dtype=np.uint8), received_ns=t + 5 * MS)
    for k in range(int(seconds * 50) + 3):  # the poses (at 50 Hz, sooner than the images) run 40 ms further
        buffer.streams.add_pose(SIM.state.topic, k * 20 * MS, np.array([k * 0.02, 0, 0]), DOWN)
        buffer.streams.add_pose(SIM.action.topic, k * 20 * MS, np.array([k * 0.02 + 1, 0, 0]), DOWN)
    return buffer


def test_a_context_from_whatever_frames_arrived() -> None:
    """Frames lost in transport: the grid shifts by up to the tolerance to fit the ones that came, so a
    camera delivering 8 of its 30 frames/s still gives a context (the newest frame 100 ms back is often
    missing), each image within the tolerance of its grid time, the states at the grid times."""
    found = 0
    for seed in range(50):
        buffer = lossy_buffer(8.0, seed)
        now = 3000 * MS
        try:
            context = buffer.context(now, max_age_ns=1000 * MS)
        except InputError as error:
            assert "images/s received of the camera's 30.0 Hz" in str(error)
            continue
        found += 1
        assert context.sync_error_ms <= 30 and now - context.stamp_ns <= 1000 * MS
        np.testing.assert_allclose(context.states[:, 0], [(context.stamp_ns / 1e9 - 0.1), context.stamp_ns / 1e9],
                                   atol=1e-6)
    assert found >= 45  # the rest have no two frames 67-133 ms apart in the last second: nothing fits
    exact = ContextBuffer(SIM, 2, 16, 100 * MS, Window(30 * MS, 200 * MS))
    for t in (0, 67 * MS, 167 * MS):  # 100 ms apart only at 67 -> 167 ms
        exact.add_image(t, np.zeros((24, 30, 3), np.uint8))
    for k in range(10):
        exact.streams.add_pose(SIM.state.topic, k * 20 * MS, np.array([k * 0.02, 0, 0]), DOWN)
        exact.streams.add_pose(SIM.action.topic, k * 20 * MS, np.array([k * 0.02, 0, 0]), DOWN)
    assert exact.context(170 * MS, 10**9).sync_error_ms == 0.0  # the grid at an image when it fits


def test_the_received_rate_beside_the_cameras_own() -> None:
    buffer = lossy_buffer(2.0, seed=3)
    rate = buffer.camera_rate
    assert rate.received_hz(3005 * MS) < 4 and rate.stamped_hz(3005 * MS) == pytest.approx(30.0, rel=0.05)
    with pytest.raises(InputError, match=r"context is stale.*images/s received of the camera's 30.0 Hz \(by their "
                                         r"stamps\); frames are lost on the way"):
        lossy_buffer(1.0, seed=1, seconds=6.0).context(6000 * MS, max_age_ns=10 * MS)
    full = lossy_buffer(30.0)
    assert full.camera_rate.received_hz(3005 * MS) == pytest.approx(30.0, abs=1.0)
    assert "lost" not in full.camera_rate.describe(3005 * MS)


def test_the_status_on_diagnostics() -> None:
    from vidpred_ros.serve.status import ERROR, OK, WARN, CallStats, predictor_status

    calls = CallStats()
    healthy = predictor_status(lossy_buffer(30.0), calls, 3005 * MS, 1000 * MS, {"model": "m"})
    assert healthy.level == OK and healthy.values["model"] == "m" and healthy.values["sync error ms"] == "0.0"
    assert float(healthy.values["context age s"]) < 0.05 and healthy.values["camera stamped Hz"] == "30.0"
    calls.record(False, 0.01, 0.0, "actions has 7 values")
    assert predictor_status(lossy_buffer(30.0), calls, 3005 * MS, 1000 * MS, {}).level == WARN
    lossy = predictor_status(lossy_buffer(4.0, seed=2), CallStats(), 3005 * MS, 1000 * MS, {})
    assert lossy.level in (WARN, ERROR) and "of 30.0 per second arrive" in lossy.message
    stale = predictor_status(lossy_buffer(30.0), CallStats(), 9000 * MS, 1000 * MS, {})
    assert stale.level == ERROR and stale.message == "context is stale" and stale.values["context age s"] == "-"
    assert stale.values["context"].startswith("context is stale: the newest image is 6.00 s old")
    # Short messages that say a thing once (ros2 topic echo cuts long strings); the detail is a value.
    empty = ContextBuffer(SIM, 2, 16, 100 * MS, Window(30 * MS, 200 * MS))
    none = predictor_status(empty, CallStats(), 0, 1000 * MS, {})
    assert none.message == "no context yet" and "no context yet: received 0 image(s)" in none.values["context"]
    assert none.values["camera stamped Hz"] == "-"


@pytest.mark.parametrize("case, expected", [("exact", 30.0), ("jitter", 30.0), ("bursts", 30.0), ("lost 93 %", 30.0),
                                            ("lost half, jitter", 30.0), ("10 Hz, jitter", 10.0),
                                            ("late now and then", 30.0), ("late every third", 30.0)])
def test_the_cameras_rate_by_its_stamps(case: str, expected: float) -> None:
    """Lost frames leave gaps of whole periods, a busy sender's clock jitters, a late frame sent with the
    next one leaves a gap of a millisecond, and a sender on a frame clock that is late now and then leaves a
    long gap and a short one: the rate by the stamps is the sender's in each case."""
    rng = np.random.default_rng(0)
    period = 1e9 / (10 if case.startswith("10 Hz") else 30)
    stamps = np.arange(0, 5e9, period)
    if "jitter" in case:
        stamps = stamps + rng.uniform(-0.2, 0.2, len(stamps)) * period
    if case == "bursts":
        stamps = np.sort(np.concatenate([stamps, stamps[::7] + 1.28e6]))
    if case.startswith("lost"):
        stamps = stamps[rng.random(len(stamps)) < (0.07 if "93" in case else 0.5)]
    if case == "late now and then":  # one frame in 15 late by 0.3-0.7 period, the next one on time
        stamps = stamps + (rng.random(len(stamps)) < 1 / 15) * rng.uniform(0.3, 0.7, len(stamps)) * period
    if case == "late every third":  # gaps of 37.0, 29.6, 33.3 ms over and over, as a busy node's clock gave
        stamps = stamps + (np.arange(len(stamps)) % 3 == 0) * 3.7e6 + rng.uniform(0, 0.1e6, len(stamps))
    meter = RateMeter()
    for stamp in stamps.astype(np.int64):
        meter.add(int(stamp) + 5 * MS, int(stamp))
    assert meter.stamped_hz(int(stamps[-1]) + 10 * MS) == pytest.approx(expected, rel=0.05)


@pytest.fixture
def core() -> PredictorCore:
    torch.manual_seed(0)
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16, context_frames=2))
    return PredictorCore(model, ServeOptions(max_candidate_steps=100, chunk_size=3))


def context(k: int = 2) -> Context:
    rng = np.random.default_rng(0)
    return Context(rng.integers(0, 256, (k, 16, 16, 3), dtype=np.uint8), rng.normal(size=(k, 5)).astype(np.float32),
                   rng.normal(size=(k - 1, 5)).astype(np.float32), 0, 0.0, (16, 16))


def test_predict_shapes_and_chunking_match_one_batch(core: PredictorCore) -> None:
    actions = np.random.default_rng(1).normal(size=(7, 4, 5)).astype(np.float32)
    result = core.predict(context(), PredictRequest(actions.reshape(-1), 7, 4, return_frames=True, return_masks=True))
    assert result.frames.shape == (7, 4, 16, 16, 3) and result.frames.dtype == np.uint8
    assert result.masks.shape == (7, 4, 12, 16, 16) and result.states.shape == (7, 4, 5)
    np.testing.assert_allclose(result.masks.sum(axis=2), 1.0, atol=1e-5)
    whole = PredictorCore(core.model, ServeOptions(chunk_size=100)).predict(context(),
                                                                     PredictRequest(actions.reshape(-1), 7, 4))
    assert np.abs(whole.frames.astype(int) - result.frames.astype(int)).max() <= 1
    assert core.warm_up() > 0


def test_bf16_only_where_the_cpu_has_it(monkeypatch) -> None:
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16, context_frames=2))
    monkeypatch.setattr("vidpred_ros.model.device.native_bf16", lambda device: False)  # a CPU without AMX/BF16
    warnings: list[str] = []
    emulated = PredictorCore(model, ServeOptions(precision="bf16"), warn=warnings.append)
    assert emulated.precision == "fp32" and "no native bf16" in warnings[0]
    assert emulated.model.enc0.weight.is_contiguous(memory_format=torch.channels_last)  # fp32's layout on a CPU
    monkeypatch.setattr("vidpred_ros.model.device.native_bf16", lambda device: True)
    native = PredictorCore(build_model(model.config), ServeOptions(precision="bf16"), warn=warnings.append)
    assert native.precision == "bf16" and len(warnings) == 1
    assert native.model.enc0.weight.is_contiguous()


def test_int8_only_where_the_cpu_has_it_and_the_checkpoint_is_calibrated(monkeypatch) -> None:
    from vidpred_ros.model.int8 import ACTIVATION_LEVELS, Int8Conv2d, activation_levels, calibrate

    torch.manual_seed(0)
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16, context_frames=2))
    actions = np.random.default_rng(1).normal(size=(5, 3, 5)).astype(np.float32)
    request = PredictRequest(actions.reshape(-1), 5, 3, return_frames=True)
    warnings: list[str] = []
    monkeypatch.setattr("vidpred_ros.model.device.native_int8", lambda device: True)
    uncalibrated = PredictorCore(model, ServeOptions(precision="int8"), warn=warnings.append)
    assert uncalibrated.precision == "fp32" and "no int8 calibration" in warnings[-1]
    exact = uncalibrated.predict(context(), request).frames

    model.int8_ranges = calibrate(uncalibrated.model, lambda _: uncalibrated.predict(context(), request))
    int8 = PredictorCore(model, ServeOptions(precision="int8"), warn=warnings.append)
    assert int8.precision == "int8" and isinstance(int8.model.lstm1.gates, Int8Conv2d) and len(warnings) == 1
    assert not isinstance(model.lstm1.gates, Int8Conv2d)  # the caller's model is left as it was
    # Within 3 of 255 levels; twice that with the 7-bit activations of a CPU without VNNI.
    tolerance = 3 * ACTIVATION_LEVELS // activation_levels()
    assert np.abs(int8.predict(context(), request).frames.astype(int) - exact.astype(int)).max() <= tolerance

    monkeypatch.setattr("vidpred_ros.model.device.native_int8", lambda device: False)  # no VNNI or AMX
    fallback = PredictorCore(model, ServeOptions(precision="int8"), warn=warnings.append)
    assert fallback.precision == "fp32" and "has no native int8" in warnings[-1]


@pytest.mark.parametrize("request_,message", [
    (PredictRequest(np.zeros(10, np.float32), 2, 2), "actions has 10 values; num_candidates x horizon x action_dim"),
    (PredictRequest(np.zeros(0, np.float32), 0, 2), r"num_candidates must be in \[1, 100\], got 0"),
    (PredictRequest(np.zeros(101 * 5, np.float32), 101, 1), r"num_candidates must be in \[1, 100\], got 101"),
    (PredictRequest(np.zeros(51 * 2 * 5, np.float32), 51, 2), "exceeds the limit max_candidate_steps=100"),
    (PredictRequest(np.array([0, 0, np.nan, 0, 0], np.float32), 1, 1), r"actions\[2\] is nan"),
])
def test_bad_requests_are_named(core: PredictorCore, request_, message) -> None:
    with pytest.raises(InputError, match=message):
        core.predict(context(), request_)


def test_srv_definition_parses_with_rosbags() -> None:
    text = (ROOT / "srv" / "PredictActions.srv").read_text()
    request, response = text.split("\n---\n")
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register({**get_types_from_msg(request, "vidpred_ros/msg/PredictActions_Request"),
                    **get_types_from_msg(response, "vidpred_ros/msg/PredictActions_Response")})
    fields = [name for name, _ in store.fielddefs["vidpred_ros/msg/PredictActions_Request"][1]]
    assert fields[:3] == ["actions", "num_candidates", "horizon"] and "publish" in fields
    answer = [name for name, _ in store.fielddefs["vidpred_ros/msg/PredictActions_Response"][1]]
    assert {"success", "message", "frames", "masks", "states", "model_seconds", "total_seconds"} <= set(answer)


def test_pose_and_stamp_conversion_with_rosbags_classes() -> None:
    t = get_typestore(Stores.ROS2_JAZZY).types
    msg = t["geometry_msgs/msg/PoseStamped"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=3, nanosec=5), frame_id="b"),
        pose=t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
                                         orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    position, quaternion = pose_to_arrays(msg)
    assert position.tolist() == [1, 2, 3] and quaternion.tolist() == [0, 0, 0, 1]
    assert stamp_to_ns(msg.header.stamp) == 3_000_000_005


def test_scoring_in_chunks_matches_scoring_the_whole_rollout(core: PredictorCore) -> None:
    from vidpred_ros.robot.preprocess import to_model_input
    from vidpred_ros.serve.costs import Goal, pixel_maps_at, score

    actions = np.random.default_rng(2).normal(size=(7, 4, 5)).astype(np.float32)
    goal = Goal(designated_pixels=np.array([[3.0, 4.0], [10.5, 12.0]]), goal_pixels=np.array([[8.0, 8.0], [1.0, 2.0]]))
    result = core.predict(context(), PredictRequest(actions.reshape(-1), 7, 4, return_frames=False, goal=goal,
                                                    return_step_costs=True))
    assert result.frames is None and result.masks is None  # a planner's answer is small
    assert result.costs.shape == (7,) and result.step_costs.shape == (7, 4)
    assert result.pixel_positions.shape == (7, 4, 2, 2)
    ctx = context()
    whole = core.model.rollout(torch.from_numpy(to_model_input(ctx.frames)), torch.from_numpy(ctx.states),
                               torch.from_numpy(ctx.actions), torch.from_numpy(actions),
                               pixel_maps=pixel_maps_at(goal.designated_pixels, 16))
    reference = score(whole, goal)
    np.testing.assert_allclose(result.costs, reference.costs.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(result.pixel_positions, reference.pixel_positions.numpy(), rtol=1e-5, atol=1e-5)
    image_goal = Goal(goal_image=ctx.frames[-1])
    by_image = core.predict(ctx, PredictRequest(actions.reshape(-1), 7, 4, return_frames=False, goal=image_goal))
    assert by_image.costs.shape == (7,) and by_image.pixel_positions is None and by_image.step_costs is None


def test_bad_goals_are_refused_before_the_rollout(core: PredictorCore) -> None:
    from vidpred_ros.serve.costs import Goal

    goal = Goal(designated_pixels=np.array([[30.0, 4.0]]), goal_pixels=np.array([[8.0, 8.0]]))
    with pytest.raises(InputError, match=r"designated_pixels\[0\] = \[30.0, 4.0\] \(model pixels\) lies outside"):
        core.predict(context(), PredictRequest(np.zeros(10, np.float32), 1, 2, goal=goal))


def test_camera_goals_become_model_goals() -> None:
    from vidpred_ros.serve.goals import camera_goal

    goal = camera_goal(np.array([40.5, 20.5, 80.0, 64.0], np.float32), np.array([16.0, 0.0, 143.0, 127.0]), None,
                       np.zeros(0), (160, 128), 64)
    np.testing.assert_allclose(goal.designated_pixels, [[12.0, 10.0], [31.75, 31.75]])
    np.testing.assert_allclose(goal.goal_pixels, [[-0.25, -0.25], [63.25, 63.25]])
    image = camera_goal(np.zeros(0), np.zeros(0), np.full((128, 160, 3), 7, np.uint8), np.ones(3), (160, 128), 64)
    assert image.goal_image.shape == (64, 64, 3) and image.step_weights.tolist() == [1, 1, 1]
    assert camera_goal(np.zeros(0), np.zeros(0), None, np.zeros(0), (160, 128), 64) is None
    with pytest.raises(InputError, match="designated_pixels has 3 values"):
        camera_goal(np.zeros(3), np.zeros(2), None, np.zeros(0), (160, 128), 64)
    with pytest.raises(InputError, match="step_weights were given without a goal"):
        camera_goal(np.zeros(0), np.zeros(0), None, np.ones(2), (160, 128), 64)


def test_a_stochastic_model_answers_samples_of_every_candidate_and_their_costs() -> None:
    from vidpred_ros.serve.costs import Goal, over_samples, pixel_maps_at, score

    torch.manual_seed(0)
    model = build_model(ModelConfig.for_name("cdna-sv2p", "small", image_size=16, context_frames=2)).eval()
    core = PredictorCore(model, ServeOptions(chunk_size=8))  # 2 candidates of 4 samples a chunk
    actions = np.random.default_rng(1).normal(size=(5, 3, 5)).astype(np.float32)
    goal = Goal(designated_pixels=np.array([[3.0, 4.0]]), goal_pixels=np.array([[12.0, 12.0]]))
    request = PredictRequest(actions.reshape(-1), 5, 3, return_frames=True, goal=goal, num_samples=4,
                             worst_fraction=0.25, return_step_costs=True, seed=7)
    result = core.predict(context(), request)
    assert result.samples == 4 and result.frames.shape == (20, 3, 16, 16, 3) and result.states.shape == (20, 3, 5)
    assert result.sample_costs.shape == (5, 4) and result.costs.shape == (5,) and result.step_costs.shape == (5, 3)
    np.testing.assert_allclose(result.costs, result.sample_costs.max(axis=1), rtol=1e-6)  # the worst of 4
    frames = result.frames.reshape(5, 4, 3, 16, 16, 3)
    assert (frames[:, 0] != frames[:, 1]).any()  # the samples of a candidate differ
    # The same draws as one rollout of the model itself, scored the same way.
    reference = model.rollout(torch.from_numpy(context().frames).permute(0, 3, 1, 2).float() / 255,
                              torch.from_numpy(context().states), torch.from_numpy(context().actions),
                              torch.from_numpy(actions), samples=4, generator=torch.Generator().manual_seed(7),
                              pixel_maps=pixel_maps_at(goal.designated_pixels, 16), chunk_size=2)
    np.testing.assert_allclose(result.sample_costs.reshape(-1), score(reference, goal).costs.numpy(), rtol=1e-4)
    again = core.predict(context(), request)
    np.testing.assert_array_equal(again.sample_costs, result.sample_costs)  # same seed, same answer
    mean = core.predict(context(), PredictRequest(actions.reshape(-1), 5, 3, return_frames=False, goal=goal,
                                                  num_samples=4, seed=7))
    np.testing.assert_allclose(mean.costs, result.sample_costs.mean(axis=1), rtol=1e-5)
    np.testing.assert_allclose(over_samples(torch.tensor([[1.0, 4.0, 2.0, 3.0]]), 0.5).numpy(), [3.5])
    for bad, message in ((dict(num_samples=0), "num_samples"), (dict(worst_fraction=0.0), "worst_fraction"),
                         (dict(num_samples=2000), "num_samples")):
        with pytest.raises(InputError, match=message):
            core.predict(context(), PredictRequest(actions.reshape(-1), 5, 3, **bad))
    with pytest.raises(InputError, match="num_candidates x num_samples x horizon = 5 x 1000 x 5 = 25000 exceeds"):
        core.predict(context(), PredictRequest(np.zeros(5 * 5 * 5, np.float32), 5, 5, num_samples=1000))


def test_a_deterministic_model_answers_its_one_future_whatever_the_samples(core: PredictorCore) -> None:
    actions = np.random.default_rng(1).normal(size=(3, 4, 5)).astype(np.float32)
    result = core.predict(context(), PredictRequest(actions.reshape(-1), 3, 4, num_samples=16))
    assert result.samples == 1 and result.frames.shape[0] == 3
