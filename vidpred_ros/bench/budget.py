"""`vidpred bench-budget`: the predictor's time estimate against the real time, while a CPU load comes and goes.

The request is a planner's (N candidates x T steps, scored against designated
pixels, no frames back), sent back to back to ``PredictorCore`` as the node's
service thread sends them. Before each one the estimate the node would check
its budget against is taken; busy processes (one per core by default) run from
``load_from`` to ``load_until`` seconds, and each phase gets at least one request however slow
the machine (the load lasts until one request has run under it). Between requests the core gets the idle
moments the node gives it (``maintain``). With ``max_request_seconds`` between
the quiet and the loaded time, the loaded requests are refused and the report
says how soon after the load stopped the node answered again.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from vidpred_ros import assets
from vidpred_ros.bench.plan import planning_scene
from vidpred_ros.bench.timing import machine
from vidpred_ros.cpu_load import CPUHogs
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.options import check, option
from vidpred_ros.resources import cores
from vidpred_ros.serve.core import PredictorCore, PredictRequest, RuntimeOptions, ServeOptions

#: Requests after a change of load that the settled figures leave out.
SETTLING_REQUESTS = 2


@dataclass(frozen=True)
class BudgetBenchOptions(RuntimeOptions):
    checkpoint: str | None = option(None, "model: a .safetensors file or a shipped name (default: cdna_small)")
    candidates: int = option(100, "candidates per request (the planner's CEM samples)", low=1)
    horizon: int = option(8, "steps per candidate (the planner's horizon)", low=1)
    seconds: float = option(90.0, "how long to send requests", above=0.0)
    load_from: float = option(25.0, "second at which the busy processes start", low=0.0)
    load_until: float = option(55.0, "second at which they stop", low=0.0)
    hogs: int = option(0, "busy processes (0: one per core)", low=0)
    max_request_seconds: float = option(1e9, "the node's time budget (default: none, every request runs)",
                                        above=0.0)
    deadline_seconds: float = option(0.0, "then, with the estimate forced low, how far past a budget of this "
                                          "many seconds requests of several shapes run (0: skip)", low=0.0)

    def __post_init__(self) -> None:
        check(self)
        if self.load_until < self.load_from:
            raise InputError(f"load_until ({self.load_until:g}) must not come before load_from ({self.load_from:g})")
        if self.load_from >= self.seconds:
            raise InputError(f"load_from ({self.load_from:g}) must come before seconds ({self.seconds:g})")


def benchmark_budget(options: BudgetBenchOptions) -> dict[str, Any]:
    o = options
    runtime = {f.name: getattr(o, f.name) for f in dataclasses.fields(RuntimeOptions)}
    core = PredictorCore(load_model(assets.model_path(o.checkpoint)),
                         ServeOptions(**runtime, max_request_seconds=o.max_request_seconds,
                                      max_candidate_steps=10**7))
    core.warm_up()
    scene = planning_scene(core)
    goal, context = scene.goal, scene.context
    actions = np.tile(scene.commanded.astype(np.float32), o.candidates * o.horizon)
    request = PredictRequest(actions, o.candidates, o.horizon, return_frames=False, goal=goal)
    hogs = CPUHogs(o.hogs or cores())
    rows: list[dict[str, Any]] = []
    load_stopped = o.load_until
    start = time.monotonic()
    try:
        while (now := time.monotonic() - start) < o.seconds or not _every_phase_sent(rows, o):
            loaded = _loaded(now, rows, o)
            if loaded and not hogs.running:
                hogs.start()
            elif not loaded and hogs.running:
                hogs.stop()
                load_stopped = now
            estimate = core.estimate(request)
            row = {"t": round(now, 2), "loaded": loaded, "estimate_s": estimate}
            try:
                row["actual_s"] = core.predict(context, request).model_seconds
                row["error"] = estimate / row["actual_s"] - 1
            except InputError as error:
                row["refused"] = str(error)
                deadline = time.monotonic() + 0.5  # the planner's retry; the node is idle meanwhile
                while time.monotonic() < deadline:
                    core.maintain()
                    time.sleep(0.05)
            rows.append(row)
    finally:
        hogs.stop()
    overruns = _deadline_overruns(core, context, goal, o.deadline_seconds) if o.deadline_seconds else None
    return {"model": f"{core.config.name}/{core.config.preset}", "threads": torch.get_num_threads(),
            "candidates": o.candidates, "horizon": o.horizon, "designated_pixels": len(goal.designated_pixels),
            "hogs": hogs.count, "load_from_s": o.load_from, "load_until_s": o.load_until,
            "max_request_seconds": o.max_request_seconds, "probes": core.probes, **machine(),
            "load_stopped_s": round(load_stopped, 2), "phases": _phases(rows, o, load_stopped), "deadline": overruns,
            "requests": rows}


#: Request shapes (candidates, steps) for the deadline check: one long candidate (a single chunk), a planner's
#: width over many steps, and many candidates of a few steps (many chunks).
DEADLINE_SHAPES = ((1, 2000), (100, 200), (2000, 10))


def _deadline_overruns(core: PredictorCore, context: Any, goal: Any, budget: float) -> list[dict[str, Any]]:
    """Each shape's time past ``budget`` when a too-low estimate lets it start (a machine slower than
    measured), against the time of one of its steps (a 4-step request of its chunk's width, per step)."""
    unbudgeted, budgeted = (dataclasses.replace(core.options, max_request_seconds=seconds)
                            for seconds in (float("inf"), budget))
    action_dim, pixels = core.config.action_dim, len(goal.designated_pixels)
    rows = []
    for candidates, steps in DEADLINE_SHAPES:
        width = min(core.chunk_size(pixels), candidates)
        core.options = unbudgeted  # the step's time, however slow the machine is now
        start = time.perf_counter()
        core.predict(context, PredictRequest(np.zeros(width * 4 * action_dim, np.float32), width, 4,
                                             return_frames=False, goal=goal))
        step = (time.perf_counter() - start) / 4
        core.options = budgeted
        core.cost.load = 1e-6  # an estimate far too low: the request starts and meets its deadline
        start = time.perf_counter()
        try:
            core.predict(context, PredictRequest(np.zeros(candidates * steps * action_dim, np.float32), candidates,
                                                 steps, return_frames=False, goal=goal))
            stopped = None
        except InputError as error:
            stopped = str(error)
        past = time.perf_counter() - start - budget
        rows.append({"candidates": candidates, "horizon": steps, "past_budget_s": round(past, 3),
                     "step_s": round(step, 3), "past_budget_in_steps": round(past / step, 2), "stopped": stopped})
    return rows


def _loaded(now: float, rows: list[dict[str, Any]], o: BudgetBenchOptions) -> bool:
    """Whether the next request runs under load: from ``load_from`` until ``load_until``, and until at least
    one request has, however slow the machine (one request may outlast the whole loaded window)."""
    if now < o.load_from:
        return False
    return now < o.load_until or not any(r["loaded"] for r in rows)


def _every_phase_sent(rows: list[dict[str, Any]], o: BudgetBenchOptions) -> bool:
    """At least one request under the load and one after it (where the run lasts past ``load_until``)."""
    after = o.load_until >= o.seconds or any(r["t"] >= o.load_until and not r["loaded"] for r in rows)
    return after and any(r["loaded"] for r in rows)


def _phases(rows: list[dict[str, Any]], o: BudgetBenchOptions, load_stopped: float) -> dict[str, dict[str, Any]]:
    """Per phase (quiet, loaded, quiet again): the estimate's error once settled, refusals, and how soon
    after the load stopped a request was answered again."""
    phases = {"quiet_before": [r for r in rows if r["t"] < o.load_from],
              "loaded": [r for r in rows if r["loaded"]],
              "quiet_after": [r for r in rows if r["t"] >= o.load_until and not r["loaded"]]}
    summary = {}
    for name, phase in phases.items():
        answered = [r for r in phase[SETTLING_REQUESTS:] if "actual_s" in r]
        errors = [abs(r["error"]) for r in answered]
        summary[name] = {"requests": len(phase), "refused": sum("refused" in r for r in phase),
                         "actual_s_median": statistics.median([r["actual_s"] for r in answered]) if answered
                         else None,
                         "settled_abs_error_median": statistics.median(errors) if errors else None,
                         "settled_abs_error_max": max(errors) if errors else None,
                         "settled_within_30_percent": sum(e <= 0.3 for e in errors) / len(errors) if errors
                         else None}
    first = next((r for r in phases["quiet_after"] if "actual_s" in r), None)
    summary["quiet_after"]["answered_again_after_s"] = None if first is None else round(first["t"] - load_stopped, 2)
    return summary
