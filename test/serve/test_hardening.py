"""The serving core against bad and hostile input: bounded memory, time and answers, every refusal named,
every answer finite, and a fuzz test of 1,500 bad requests interleaved with valid ones."""

import dataclasses
import resource
import tracemalloc

import numpy as np
import pytest
import torch

from vidpred_ros.errors import InputError
from vidpred_ros.model import ModelConfig, build_model
from vidpred_ros.model.device import resolve_device
from vidpred_ros.serve.context import Context, explicit_context
from vidpred_ros.serve.core import (
    NotFinite,
    PredictorCore,
    PredictRequest,
    ServeOptions,
)
from vidpred_ros.serve.costs import Goal
from vidpred_ros.serve.goals import camera_goal

MS = 1_000_000


@pytest.fixture(scope="module")
def core() -> PredictorCore:
    torch.manual_seed(0)
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16, context_frames=2))
    return PredictorCore(model, ServeOptions(max_candidate_steps=200, chunk_size=8, max_designated_pixels=8,
                                             max_response_bytes=400_000))


def context() -> Context:
    rng = np.random.default_rng(0)
    return Context(rng.integers(0, 255, (2, 16, 16, 3), dtype=np.uint8), rng.normal(size=(2, 5)).astype(np.float32),
                   rng.normal(size=(1, 5)).astype(np.float32), 0, 0.0, (20, 16))


def test_designated_pixels_and_answers_are_bounded(core: PredictorCore) -> None:
    many = np.tile([[5.0, 5.0]], (9, 1))
    with pytest.raises(InputError, match="9 designated pixels exceed the limit max_designated_pixels=8"):
        core.predict(context(), PredictRequest(np.zeros(5), 1, 1, goal=Goal(many, many)))
    # 200 candidate steps of frames and float32 masks (12 x 16 x 16) are 2.6 MB: over 400 kB.
    with pytest.raises(InputError, match=r"the answer would be 2\.\d MiB .* masks_uint8"):
        core.predict(context(), PredictRequest(np.zeros(200 * 5), 200, 1, return_masks=True))
    small = core.predict(context(), PredictRequest(np.zeros(20 * 5), 20, 1, return_masks=True, masks_uint8=True))
    exact = core.predict(context(), PredictRequest(np.zeros(20 * 5), 20, 1, return_masks=True))
    assert small.masks.dtype == np.uint8 and small.masks.nbytes * 4 == exact.masks.nbytes
    np.testing.assert_allclose(small.masks / 255.0, exact.masks, atol=0.5 / 255 + 1e-6)


def test_pixel_map_chunks_shrink_to_the_work_budget() -> None:
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16, context_frames=2))
    core = PredictorCore(model, ServeOptions(chunk_size=256, max_work_bytes=2**20))
    # 3 maps (joined to the frame, padded, moved) of 16x16 float32 per designated pixel and candidate.
    assert core.chunk_size(0) == 256 and core.chunk_size(8) == 2**20 // (3 * 8 * 16 * 16 * 4)


def test_goals_outside_the_camera_image_are_refused() -> None:
    empty = np.zeros(0)
    with pytest.raises(InputError, match=r"goal_pixels\[0\] = \[5000.0, -300.0\] lies outside the 64x48 camera"):
        camera_goal(np.array([10.0, 10.0]), np.array([5000.0, -300.0]), None, empty, (64, 48), 16)
    with pytest.raises(InputError, match="goal_image is 2x1, the camera's images are 64x48"):
        camera_goal(empty, empty, np.zeros((1, 2, 3), np.uint8), empty, (64, 48), 16)
    with pytest.raises(InputError, match="the camera image is 0x0"):
        camera_goal(np.array([1.0, 1.0]), np.array([2.0, 2.0]), None, empty, (0, 0), 16)
    with pytest.raises(InputError, match="designated_pixels must hold numbers"):
        camera_goal(np.array(["a", "b"]), np.array([2.0, 2.0]), None, empty, (64, 48), 16)


def test_explicit_contexts_must_be_one_size_at_the_rate_and_current() -> None:
    images = [np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64, 3), np.uint8)]
    states = np.zeros((2, 5))
    now = 2_000_000 * 10**9
    good = explicit_context(images, [now - 100 * MS, now], states, None, 16, 100 * MS, 30 * MS, now, 10**9)
    assert good.frames.shape == (2, 16, 16, 3) and good.camera_size == (64, 48)
    with pytest.raises(InputError, match=r"the context images differ in size: \['32x24', '64x48'\]"):
        explicit_context([images[0], np.zeros((24, 32, 3), np.uint8)], [now - 100 * MS, now], states, None, 16,
                         100 * MS, 30 * MS, now, 10**9)
    with pytest.raises(InputError, match="smaller than the model's 16x16"):
        explicit_context([np.zeros((2, 1, 3), np.uint8)] * 2, [now - 100 * MS, now], states, None, 16, 100 * MS,
                         30 * MS, now, 10**9)
    with pytest.raises(InputError, match="must be 100 ms apart"):
        explicit_context(images, [now - 300 * MS, now], states, None, 16, 100 * MS, 30 * MS, now, 10**9)
    with pytest.raises(InputError, match="the newest context image is 1999999.90 s old"):  # a context stamped 1970
        explicit_context(images, [0, 100 * MS], states, None, 16, 100 * MS, 30 * MS, now, 10**9)


def test_unavailable_devices_are_named() -> None:
    with pytest.raises(InputError, match="is not a torch device"):
        resolve_device("gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA is not available on this machine"):
            resolve_device("cuda")


BAD_VALUES = [None, "3", 3.5, -1, 0, True, 10**12, [1, 2], {"a": 1}, b"x", np.nan, float("inf"), object()]


def bad_request(rng: np.random.Generator) -> PredictRequest:
    """A request with one or more fields of the wrong type, size or value."""
    n, t = int(rng.integers(1, 5)), int(rng.integers(1, 4))
    request = PredictRequest(rng.normal(size=n * t * 5).astype(np.float32), n, t, return_frames=False)

    def pick(values: list) -> object:
        return values[int(rng.integers(len(values)))]

    for _ in range(int(rng.integers(1, 3))):
        field = pick(["actions", "num_candidates", "horizon", "return_frames", "return_masks", "goal",
                      "return_step_costs", "masks_uint8", "goal_pixels", "goal_weights", "goal_image", "size",
                      "far", "far", "heavy_weights"])
        if field == "far":  # finite, but nothing the model was trained on: float32's largest, 1e30, 2^62
            far = pick([np.float32(3.4e38), 1e30, -1e30, 2.0 ** 62, 1e4])
            request.actions = rng.normal(size=n * t * 5).astype(np.int64 if far == 2.0 ** 62 else np.float64)
            request.actions[int(rng.integers(request.actions.size))] = far
        elif field == "actions":
            request.actions = pick([None, "abc", [[1, 2], [3]], np.array(["1.0"] * (n * t * 5)),
                                    np.full(n * t * 5, np.nan), np.zeros(n * t * 5 + 1), {"x": 1}, 5.0,
                                    np.full(n * t * 5, np.inf, np.float32)])
        elif field in ("num_candidates", "horizon"):
            setattr(request, field, pick(BAD_VALUES))
        elif field in ("return_frames", "return_masks", "return_step_costs", "masks_uint8"):
            setattr(request, field, pick([None, "yes", 1, 0, [True], np.array([True, False])]))
        elif field == "goal":
            request.goal = pick(["goal", 3, {"designated_pixels": [1, 2]}, [np.zeros((1, 2))]])
        elif field == "goal_pixels":
            request.goal = Goal(pick([np.zeros((1, 3)), np.full((1, 2), np.nan), np.zeros((0, 2)), "px",
                                      np.array([[-5.0, 3.0]]), np.array([["a", "b"]])]), np.zeros((1, 2)))
        elif field == "goal_weights":
            request.goal = Goal(np.ones((1, 2)), np.ones((1, 2)), step_weights=pick(
                [np.ones(t + 1), np.array([-1.0] * t), "w", np.full(t, np.nan), [1.0] * t]))
        elif field == "heavy_weights":  # finite weights whose weighted sum would overflow float32
            request.goal = Goal(np.ones((1, 2)), np.ones((1, 2)), step_weights=np.full(
                t, pick([np.float32(3.4e38), 1e30, 1e7, 2e6]), np.float32))
        elif field == "goal_image":
            request.goal = Goal(goal_image=pick([np.zeros((16, 16, 3)), np.zeros((8, 8, 3), np.uint8), "img", None]))
        else:  # too large: answer or pixel count
            request.num_candidates, request.horizon = 200, 1
            request.actions = np.zeros(200 * 5, np.float32)
            request.return_frames = request.return_masks = True
    return request


#: What a refusal names: the request's fields, or the limits that bound them.
FIELDS = ("actions", "num_candidates", "horizon", "return_frames", "return_masks", "return_step_costs", "masks_uint8",
          "goal", "designated_pixels", "goal_pixels", "step_weights", "goal_image", "max_answer_bytes",
          "max_candidate_steps", "max_request_seconds")


def bad_context(rng: np.random.Generator, good: Context) -> Context:
    """The live context with one array of the wrong shape, type or value."""
    name = ("frames", "states", "actions")[int(rng.integers(3))]
    value = getattr(good, name)
    bad = [value[:1], value.astype(np.float64) if name == "frames" else value.astype(np.int8),
           np.full_like(value, np.nan) if name != "frames" else value[..., :1], None, "x"]
    if name != "frames":
        far = value.copy()
        with np.errstate(over="ignore"):  # 1e300 in a float32 array is infinite: refused as such
            far.reshape(-1)[int(rng.integers(far.size))] = rng.choice([1e300, -1e300, 3.4e38, 1e6])
        bad.append(far)
    return dataclasses.replace(good, **{name: bad[int(rng.integers(len(bad)))]})


def test_2300_bad_requests_name_their_field_and_valid_ones_stay_identical(core: PredictorCore) -> None:
    rng = np.random.default_rng(0)
    ctx = context()
    valid = PredictRequest(rng.normal(size=4 * 3 * 5).astype(np.float32), 4, 3, return_masks=True,
                           goal=Goal(np.array([[5.0, 6.0]]), np.array([[9.0, 9.0]])), return_step_costs=True)
    reference = core.predict(ctx, valid)
    refused = accepted = 0
    peak = []
    for index in range(2600):
        if index % 10 == 0:
            again = core.predict(ctx, valid)
            for name in ("frames", "masks", "states", "costs", "step_costs", "pixel_positions"):
                np.testing.assert_array_equal(getattr(again, name), getattr(reference, name), err_msg=name)
            peak.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
            continue
        in_context = index % 10 == 5
        try:
            answer = core.predict(bad_context(rng, ctx), valid) if in_context else core.predict(ctx, bad_request(rng))
            # A "bad" change that happens to be valid (return_frames 0 -> a bool) is fine, answered finitely.
            for name in ("frames", "masks", "states", "costs", "step_costs"):
                values = getattr(answer, name)
                assert values is None or np.isfinite(values.astype(np.float64)).all(), name
            accepted += 1
        except InputError as error:
            message = str(error)
            assert message and "\n" not in message
            assert message.startswith("context") if in_context else any(f in message for f in FIELDS), message
            refused += 1
    print(f"fuzz: {refused} refused, {accepted} accepted of {refused + accepted} bad requests")
    assert refused >= 2000 and refused + accepted == 2340
    assert peak[-1] - peak[5] < 200_000  # kB: no growth once warm


def test_actions_and_states_far_outside_the_training_data_are_refused_with_the_range() -> None:
    pose = ("x", "y", "z", "pitch", "yaw")
    config = ModelConfig.for_name("cdna", "small", image_size=16, context_frames=2, action_names=pose, state_names=pose,
                                  action_mean=(0.5, 0.0, 0.1, 1.57, 0.0), action_std=(0.1, 0.1, 0.05, 0.02, 0.02),
                                  state_mean=(0.5, 0.0, 0.1, 1.57, 0.0), state_std=(0.1, 0.1, 0.05, 0.02, 0.02))
    core = PredictorCore(build_model(config), ServeOptions(chunk_size=8))
    ctx = dataclasses.replace(context(), states=np.tile(np.float32(config.state_mean), (2, 1)),
                              actions=np.float32(config.action_mean)[None])
    good = np.tile(np.float32(config.action_mean), 3)
    assert core.predict(ctx, PredictRequest(good, 3, 1)).states.shape == (3, 1, 5)
    for far in (np.float32(3.4e38), 1e30, -1e30):
        actions = good.astype(np.float64)
        actions[5] = far
        with pytest.raises(InputError, match=r"actions\[1, 0, 0\] \(x\) = .* is far outside what the model was "
                                             r"trained on: .* standard deviations from the mean 0.5; accepted -9.5 "
                                             r"to 10.5 \(max_input_deviation=100\)"):
            core.predict(ctx, PredictRequest(actions, 3, 1))
    with pytest.raises(InputError, match=r"actions\[0, 0, 0\] \(x\) = 4.61169e\+18 is far outside"):
        core.predict(ctx, PredictRequest(np.array([2 ** 62, 0, 0, 2, 0] * 3, dtype=np.int64), 3, 1))
    with pytest.raises(InputError, match=r"actions\[2\] is 1e\+300 \(it overflows float32\)"):
        core.predict(ctx, PredictRequest(np.array([0.5, 0.0, 1e300, 1.57, 0.0] * 3), 3, 1))
    millimetres = dataclasses.replace(ctx, states=ctx.states * np.float32([1000, 1000, 1000, 1, 1]))
    with pytest.raises(InputError, match=r"context states\[0, 0\] \(x\) = 500 is far outside .* accepted -9.5 to 10.5"):
        core.predict(millimetres, PredictRequest(good, 3, 1))


def test_a_model_whose_answer_is_not_finite_refuses_to_serve_and_no_such_answer_is_sent() -> None:
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16, context_frames=2))
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.mul_(1e30)
    with pytest.raises(InputError, match=r"the model answers its own warm-up .* with non-finite (states|frames)"):
        PredictorCore(model, ServeOptions(chunk_size=4)).warm_up()

    core = PredictorCore(build_model(ModelConfig.for_name("cdna", "small", image_size=16, context_frames=2)),
                         ServeOptions(chunk_size=2))
    imagine = core.model.imagine

    def poisoned(*args, **kwargs):  # a candidate whose states overflow, as an unstable model's would
        prediction = imagine(*args, **kwargs)
        prediction.states[-1, -1, 0] = float("inf")
        return prediction
    core.model.imagine = poisoned
    with pytest.raises(NotFinite, match=r"non-finite states \(candidate 1\): the model's answer is not a number"):
        core.predict(context(), PredictRequest(np.zeros(3 * 2 * 5, np.float32), 3, 2))


def test_sizes_are_checked_before_the_actions_are_copied(core: PredictorCore) -> None:
    actions = np.zeros(200 * 5, np.float64)  # an answer over the limit: refused without a copy of the actions
    big = np.zeros((5_000_000,), np.float64)
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match="the answer would be"):
            core.validate(PredictRequest(actions, 200, 1, return_masks=True))
        with pytest.raises(InputError, match="actions has 5000000 values"):
            core.validate(PredictRequest(big, 4, 1))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000, peak  # bytes: far below the 40 MB array
