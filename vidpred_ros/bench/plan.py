"""`vidpred bench-plan`: seconds per CEM replanning step, every candidate scored like the node's service."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from vidpred_ros import assets
from vidpred_ros.apps.plan_demo import (
    ClosedLoop,
    PlanDemoOptions,
    command_into,
    new_buffer,
    observe_into,
    scorer,
    task_goal,
)
from vidpred_ros.bench.timing import machine
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.model.config import PRESETS, ModelChoice
from vidpred_ros.model.device import MISSING, native_int8
from vidpred_ros.model.int8 import calibrate
from vidpred_ros.model.network import build_model
from vidpred_ros.options import option
from vidpred_ros.plan.mpc import PlanarMoves, PlannerOptions, ScoreFunction, VisualMPC
from vidpred_ros.robot.vectors import pose_to_vector
from vidpred_ros.serve.context import Context
from vidpred_ros.serve.core import PredictorCore, PredictRequest, RuntimeOptions, ServeOptions
from vidpred_ros.serve.costs import Goal
from vidpred_ros.sim.task import first_usable_task
from vidpred_ros.typed_json import dump


@dataclass(frozen=True)
class PlanBenchOptions(RuntimeOptions):
    checkpoint: str | None = option(None, "model: a .safetensors file or a shipped name (default: cdna_small)")
    model: str = option("cdna", "with --preset: time fresh weights of this model")
    preset: str | None = option(None, "time a fresh model of this preset instead of a checkpoint",
                                choices=tuple(sorted(PRESETS)))
    samples: tuple[int, ...] = option((100, 200, 400), "CEM samples per iteration, comma-separated", low=1)
    plans: tuple[str, ...] = option(("4x2", "5x3"), "distinct actions x action repeat, comma-separated")
    iterations: int = option(3, "CEM iterations", low=1)
    repeats: int = option(3, "timed replans per setting (the median is reported)", low=1)
    int8: bool = option(True, "at fp32, also time every setting with int8 convolutions where the CPU has VNNI or "
                              "AMX, interleaved (the checkpoint's calibration; a fresh preset is calibrated on "
                              "the benchmark's own context)")

    def plan_shapes(self) -> list[tuple[int, int]]:
        try:
            shapes = [tuple(int(v) for v in text.split("x")) for text in self.plans]
        except ValueError:
            shapes = []
        if not shapes or any(len(s) != 2 or min(s) < 1 for s in shapes):
            raise InputError(f"plans must look like 4x2,5x3 (distinct actions x repeat), got {list(self.plans)}")
        return shapes


def benchmark_planning(options: PlanBenchOptions) -> dict[str, Any]:
    """Seconds per replanning step (CEM iterations x samples x horizon, designated-pixel cost).

    The context is a real one: two frames of the first pushing task, through the
    node's context buffer. A preset other than the shipped checkpoint's is timed
    with fresh weights: speed does not need training.
    """

    o = options
    shapes = o.plan_shapes()
    model = build_model(ModelChoice(o.model, o.preset).config()) if o.preset else \
        load_model(assets.model_path(o.checkpoint))
    config = model.config
    runtime = {f.name: getattr(o, f.name) for f in dataclasses.fields(RuntimeOptions)}

    def served(precision: str, warn=print) -> PredictorCore:
        serve = ServeOptions(**{**runtime, "precision": precision}, max_candidate_steps=10**8,
                             max_request_seconds=1e9)
        core = PredictorCore(model, serve, warn)
        core.warm_up()
        return core

    cores = {"": served(o.precision)}
    scene = planning_scene(cores[""])
    int8_note = _int8_beside(cores, model, scene, o, served)
    rows = [_time_plans(cores, scene, config, o, count, distinct, repeat)
            for count in o.samples for distinct, repeat in shapes]
    return {"model": f"{config.name}/{config.preset}", "threads": torch.get_num_threads(), **dump(runtime),
            "precision_used": cores[""].precision, "compiled": cores[""].compiled, **int8_note, **machine(),
            "results": rows}


def _int8_beside(cores: dict[str, PredictorCore], model, scene: PlanningScene, o: PlanBenchOptions,
                 served) -> dict[str, str]:
    """Adds the int8 core where it runs beside an fp32 one; else says why it was not timed."""
    fp32 = cores[""]
    if not o.int8 or fp32.precision != "fp32":
        return {}
    if not native_int8(fp32.device):
        return {"int8": f"not timed: {fp32.device} {MISSING['int8']}"}
    if model.int8_ranges is None and not o.preset:
        return {"int8": "not timed: the checkpoint holds no int8 calibration (vidpred calibrate-int8)"}
    if model.int8_ranges is None:  # fresh weights: calibrated on this context's rollouts
        probe = PredictRequest(np.tile(np.float32(model.config.action_mean), 20 * 8), 20, 8, return_frames=False)
        model.int8_ranges = calibrate(fp32.model, lambda _: fp32.predict(scene.context, probe))
    cores["int8_"] = served("int8")
    return {}


def _time_plans(cores: dict[str, PredictorCore], scene: PlanningScene, config, o: PlanBenchOptions, count: int,
                distinct: int, repeat: int) -> dict[str, Any]:
    """One setting's replanning seconds for each core (its keys prefix its figures), the cores in turn."""
    planner = PlannerOptions(samples=count, iterations=o.iterations, elites=min(10, count),
                             distinct_actions=distinct, action_repeat=repeat, execute_steps=1)
    horizon = distinct * repeat
    # The reference, timed in turn with the planner: the bare rollout of the same N x T, no scoring.
    bare = PredictRequest(np.tile(np.float32(config.action_mean), count * horizon), count, horizon,
                          return_frames=False)
    runs = {}
    for prefix, core in cores.items():
        mpc = VisualMPC(scene.moves, planner)
        score = scene.score if not prefix else scorer(core, scene.context, scene.goal)
        mpc.plan(scene.commanded, score)  # warm-up at this batch size
        core.predict(scene.context, bare)
        runs[prefix] = (mpc, score, core, [], [])
    for _ in range(o.repeats):
        for mpc, score, core, plans, rollouts in runs.values():
            plans.append(mpc.plan(scene.commanded, score).seconds)
            rollouts.append(core.predict(scene.context, bare).model_seconds)
    frames = count * o.iterations * horizon
    row: dict[str, Any] = {"samples": count, "iterations": o.iterations, "distinct_actions": distinct,
                           "action_repeat": repeat, "horizon": horizon, "predicted_frames_per_replan": frames}
    for prefix, (_, _, _, plans, rollouts) in runs.items():
        seconds, rollout = float(np.median(plans)), float(np.median(rollouts))
        row.update({f"{prefix}seconds_per_replan": seconds, f"{prefix}predicted_frames_per_s": frames / seconds,
                    f"{prefix}bare_rollout_frames_per_s": count * horizon / rollout,
                    f"{prefix}fraction_of_bare_rollout": (frames / seconds) / (count * horizon / rollout)})
    if "int8_" in runs:
        row["int8_speedup"] = row["seconds_per_replan"] / row["int8_seconds_per_replan"]
    return row


@dataclass
class PlanningScene:
    """The planner's view of the first pushing task, for the benchmarks: moves, the commanded pose, the
    goal (model pixels), a live context and a scorer through the core."""

    moves: PlanarMoves
    commanded: np.ndarray
    goal: Goal
    context: Context
    score: ScoreFunction


def planning_scene(core: PredictorCore) -> PlanningScene:
    """The first pushing task observed for a context, as bench-plan and bench-budget plan on it."""
    config = core.config
    loop = ClosedLoop(core, PlanDemoOptions())
    task = first_usable_task(PlanDemoOptions().seed)
    try:
        buffer = new_buffer(core, loop.period_ns)
        commanded = pose_to_vector(task.command_position, task.command_orientation)
        for _ in range(config.context_frames):
            _, stamp = observe_into(task, buffer)
            command_into(task, buffer, stamp, task.command_position)
            task.step(task.command_position)
        context = buffer.context(stamp, max_age_ns=10**9)
        goal = task_goal(task, config.image_size)
    finally:
        task.close()
    return PlanningScene(loop.moves, commanded, goal, context, scorer(core, context, goal))
