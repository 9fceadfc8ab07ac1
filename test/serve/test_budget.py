"""The time budget: an estimate of each request from the shape that is served, that follows the machine's load,
and a node that a wrong estimate never leaves refusing."""

import time

import numpy as np
import pytest

from vidpred_ros.errors import InputError
from vidpred_ros.model import ModelConfig, build_model
from vidpred_ros.serve import core as core_module
from vidpred_ros.serve.context import Context
from vidpred_ros.serve.core import PredictorCore, PredictRequest, RolloutCost, ServeOptions
from vidpred_ros.serve.costs import Goal


def context() -> Context:
    rng = np.random.default_rng(0)
    return Context(rng.integers(0, 255, (2, 16, 16, 3), dtype=np.uint8), rng.normal(size=(2, 5)).astype(np.float32),
                   rng.normal(size=(1, 5)).astype(np.float32), 0, 0.0, (16, 16))


def small_core(**options) -> PredictorCore:
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16, context_frames=2))
    return PredictorCore(model, ServeOptions(**{"chunk_size": 8, "max_candidate_steps": 10**6, **options}))


def test_the_cost_of_a_request_follows_its_shape() -> None:
    """Calibrated from a wide and a narrow chunk (4 steps each): a step's fixed part is shared by a chunk, so
    one candidate costs more per candidate-step than fifty, and pixels add to every candidate-step."""
    cost = RolloutCost.calibrated(encode=0.01, wide=(50, 4 * (0.02 + 50 * 0.003)), narrow=(12, 4 * (0.02 + 12 * 0.003)),
                                  pixels=(2, 4 * (0.02 + 50 * (0.003 + 2 * 0.001))), steps=4)
    assert cost.per_step == pytest.approx(0.02) and cost.per_candidate_step == pytest.approx(0.003)
    assert cost.per_pixel_step == pytest.approx(0.001)
    # 100 x 8 with 1 designated pixel in chunks of 50: the encoding, then two chunks of 8 steps.
    assert cost.estimate(100, 8, 1, 50) == pytest.approx(0.01 + 2 * 8 * (0.02 + 50 * 0.004))
    assert cost.estimate(1, 1, 0, 50) == pytest.approx(0.01 + 0.02 + 0.003)
    noisy = RolloutCost.calibrated(0.0, (50, 1.0), (12, 1.1), (0, 0.0), steps=4)  # narrow slower: noise
    assert noisy.per_step == 0 and noisy.per_candidate_step == pytest.approx(1.0 / 4 / 50)


def test_the_load_follows_a_changing_machine_within_a_few_chunks() -> None:
    cost = RolloutCost.calibrated(0.0, (50, 1.0), (12, 0.4), (0, 0.0), steps=4)
    one_chunk = cost.chunk_seconds(50, 8, 0)
    for _ in range(5):  # a hog halves the machine
        cost.observe(2 * one_chunk, 50, 8, 0)
    assert cost.estimate(100, 8, 0, 50) == pytest.approx(2 * 2 * one_chunk, rel=0.1)
    for _ in range(5):  # and stops
        cost.observe(one_chunk, 50, 8, 0)
    assert cost.estimate(100, 8, 0, 50) == pytest.approx(2 * one_chunk, rel=0.1)
    cost.observe(100 * one_chunk, 50, 8, 0)  # one outlier (a pause) moves it boundedly
    assert cost.load < 5
    before = cost.load
    cost.observe(100 * cost.chunk_seconds(1, 1, 0), 1, 1, 0)  # a tiny chunk is little evidence
    assert cost.load / before < 1.2


def test_a_one_candidate_call_leaves_the_planners_estimate_alone() -> None:
    """The shape model prices a single candidate's fixed costs, so calls of one candidate (a user's `ros2
    service call`) do not make the estimate for a planner's hundred several times larger. The estimate is
    meant to follow the machine, whose speed moves when it is busy, so its change is compared with the
    change of the planner's request's own time (the faster of two runs), measured before and after. A
    process that starts or ends beside it in between changes the machine's speed several times over within
    a second, which no estimate can follow at once: the measurement is taken again, up to three times.
    What is measured is the estimate, not the refusal: the budget is wide enough for the planner's request
    on a machine slowed many times over (~33 s estimated beside two trainings, an evaluation and the suite)."""
    core = small_core(max_request_seconds=3600.0)
    core.warm_up()
    planner = PredictRequest(np.zeros(100 * 8 * 5, np.float32), 100, 8, return_frames=False)

    def timed() -> float:
        took = []
        for _ in range(2):
            start = time.perf_counter()
            core.predict(context(), planner)
            took.append(time.perf_counter() - start)
        return min(took)

    ratios = []
    for _ in range(3):
        took_before = timed()
        before = core.estimate(planner)  # once it has followed the planner's own requests
        for _ in range(5):
            core.predict(context(), PredictRequest(np.zeros(5, np.float32), 1, 1))
        after = core.estimate(planner)
        took_after = timed()
        ratios.append((after / before) / (took_after / took_before))
        if 0.5 < ratios[-1] < 2.0:
            break
    assert 0.5 < ratios[-1] < 2.0, ratios


def test_the_deadline_holds_inside_a_chunk() -> None:
    """One candidate of thousands of steps is a single chunk: the deadline is checked after every step, so the
    request ends about one step past its budget, not when the chunk is done."""
    unbudgeted = small_core()
    unbudgeted.warm_up()
    start = time.perf_counter()
    unbudgeted.predict(context(), PredictRequest(np.zeros(50 * 5, np.float32), 1, 50, return_frames=False))
    step = (time.perf_counter() - start) / 50
    core = small_core(max_request_seconds=0.3)
    core.warm_up()
    core.cost.load = 1e-9  # so that it is not refused beforehand
    start = time.perf_counter()
    with pytest.raises(InputError, match=r"at step \d+ of 20000 of candidates 0-0 \(0 of 1 imagined\)"):
        core.predict(context(), PredictRequest(np.zeros(20_000 * 5, np.float32), 1, 20_000, return_frames=False))
    assert time.perf_counter() - start < 0.3 + max(0.5, 20 * step)  # all 20,000 steps would take minutes


def test_a_stopping_node_ends_the_request_under_way() -> None:
    core = small_core()
    core.warm_up()
    core.stop()
    with pytest.raises(InputError, match="the node is stopping"):
        core.predict(context(), PredictRequest(np.zeros(5 * 8 * 5, np.float32), 5, 8, return_frames=False))


def test_a_time_budget_refuses_before_work_and_stops_between_steps() -> None:
    unbudgeted = small_core()
    unbudgeted.warm_up()
    start = time.perf_counter()
    unbudgeted.predict(context(), PredictRequest(np.zeros(64 * 5, np.float32), 64, 1, return_frames=False))
    n = int(4 / ((time.perf_counter() - start) / 64)) + 1  # ~4 s of work, measured: over the budget however
    # much faster or slower a shared machine is a moment later
    core = small_core(max_request_seconds=0.5)
    core.warm_up()
    assert core.cost.per_candidate_step > 0 and core.cost.per_pixel_step >= 0
    start = time.perf_counter()
    with pytest.raises(InputError, match=rf"the request would take ~\d+\.\d s on this machine now \({n} x 1 "
                                         r"candidate-steps at .* ms, measured \d+ s ago\), over "
                                         r"max_request_seconds=0.5"):
        core.predict(context(), PredictRequest(np.zeros(n * 5, np.float32), n, 1, return_frames=False))
    assert time.perf_counter() - start < 0.2  # refused before any work
    core.cost.load = 1e-9  # a machine slower than measured: the deadline stops it between steps
    with pytest.raises(InputError, match=r"stopped after 0\.\d s, at step 1 of 1 of candidates \d+-\d+ \(\d+ of "
                                         rf"{n} imagined\): over max_request_seconds=0.5"):
        core.predict(context(), PredictRequest(np.zeros(n * 5, np.float32), n, 1, return_frames=False))
    assert core.cost.load > 1e-9  # the chunks that ran before the stop moved the estimate up (how far: how
    # many ran, which a busy machine decides)
    small = core.predict(context(), PredictRequest(np.zeros(8 * 5, np.float32), 8, 1, return_frames=False))
    assert small.states.shape == (8, 1, 5)


def test_a_node_refused_by_a_wrong_estimate_recovers_when_idle(monkeypatch) -> None:
    """The estimate says a planner's request is far over the budget (a start-up beside a busy simulator, a
    load that has since gone): the request is refused, the idle core re-measures the machine with a chunk
    of the refused shape, and the same request is answered a few probes later. A right estimate is not
    re-measured while it is fresh."""
    monkeypatch.setattr(core_module, "PROBE_IDLE_S", 0.0)
    monkeypatch.setattr(core_module, "PROBE_RETRY_S", 0.0)
    # A budget far above the request's ~0.1 s: the tiny model's millisecond probes, cut into by a busy
    # machine's time slices, may say it is several times slower than it is.
    core = small_core(max_request_seconds=60.0)
    core.warm_up()
    assert not core.maintain()  # fresh: nothing to re-measure
    goal = Goal(np.array([[8.0, 8.0]], np.float32), np.array([[4.0, 4.0]], np.float32))
    request = PredictRequest(np.zeros(20 * 4 * 5, np.float32), 20, 4, return_frames=False, goal=goal)
    core.cost.load = 1e5
    answered = None
    while answered is None and core.probes < 12:
        try:
            answered = core.predict(context(), request)
        except InputError as error:
            assert "the request would take" in str(error)
            core.retry_s = 0.0  # the backoff, as if its seconds had passed
            assert core.maintain()
    assert answered is not None and answered.costs.shape == (20,)
    assert 1 <= core.probes <= 3  # a probe sets the load: one suffices on a steady machine
    assert core.last_shape == (8, 1)  # the probes ran a chunk as wide as the refused request's, with its pixel
    assert not core.maintain()


def test_probes_back_off_while_the_refusals_are_right(monkeypatch) -> None:
    monkeypatch.setattr(core_module, "PROBE_IDLE_S", 0.0)
    core = small_core(max_request_seconds=1e-4)  # nothing fits, rightly
    core.warm_up()
    request = PredictRequest(np.zeros(8 * 4 * 5, np.float32), 8, 4, return_frames=False)
    delays = []
    for _ in range(3):
        with pytest.raises(InputError, match="the request would take"):
            core.predict(context(), request)
        delays.append(core.retry_s)
        assert core.maintain(now=core.cost.updated + core.retry_s + 1e-3)
    assert delays == [2.0, 4.0, 8.0]
    with pytest.raises(InputError, match="the request would take"):
        core.predict(context(), request)
    assert core.retry_s == 8.0  # at most: a load that has gone is noticed within seconds


def test_an_encoding_held_up_at_warm_up_leaves_every_cost_positive(monkeypatch) -> None:
    """On a busy machine the encoding's own timing may come out longer than a whole request: the steps'
    costs stay positive (a negative cost would refuse nothing and estimate nothing)."""
    core = small_core()
    monkeypatch.setattr(core, "_time_encoding", lambda context: 10.0)
    core.warm_up()
    assert core.cost.per_candidate_step > 0 and core.cost.reference > 0 and core.cost.per_step >= 0
    request = PredictRequest(np.zeros(20 * 4 * 5, np.float32), 20, 4, return_frames=False)
    assert core.estimate(request) > 10.0
