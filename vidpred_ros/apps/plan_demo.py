"""`vidpred plan-demo`: visual MPC pushing objects to goal pixels in the simulator, without ROS.

Each trial is a ``PushTask`` (an object, a goal point 8-12 cm away, the tool
ready behind it). Every policy runs the same trials from the same start:

* ``cem``: visual MPC with the model: CEM over planar moves, candidates scored
  by the designated-pixel cost in the model's own terms (``PredictorCore``, as
  the node's service scores them), first ``execute_steps`` actions executed,
  then a warm replanning;
* ``mppi``: the same with MPPI as the search (``plan/mppi.py``);
* ``random``: random plans from the same action space, executed the same way;
* ``none``: the tool holds still;
* ``scripted``: a hand-written push along the true object-to-goal direction from
  simulator ground truth, a reference for what the set-up allows (no model).

The context is assembled by the node's ``ContextBuffer`` from the simulated
frames and poses, so it is exactly what the predictor node would use. The
designated pixel is re-measured before each plan from ground truth (the object
centre projected into the camera), a stand-in for a tracker.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw
from tqdm import tqdm

from vidpred_ros import assets
from vidpred_ros.errors import InputError
from vidpred_ros.fileio import atomic_write_text
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.options import check, option
from vidpred_ros.pictures.gif import GREEN, RED, tile_rows, write_gif
from vidpred_ros.plan.mpc import PlanarMoves, PlannerOptions, ScoreFunction, VisualMPC
from vidpred_ros.robot.mapping import RobotMapping
from vidpred_ros.robot.tracks import Window
from vidpred_ros.robot.vectors import pose_to_vector
from vidpred_ros.serve.context import Context, ContextBuffer
from vidpred_ros.serve.core import (
    PredictorCore,
    PredictRequest,
    RuntimeOptions,
    ServeOptions,
)
from vidpred_ros.serve.costs import Goal
from vidpred_ros.serve.goals import camera_goal
from vidpred_ros.sim.scene import OBJECT_SETS, PHYSICS, Frame
from vidpred_ros.sim.task import (
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    PushTask,
    PushTaskOptions,
    first_usable_task,
)
from vidpred_ros.typed_json import to_text

#: Policies that plan with the model, each a ``PlannerOptions.method``.
PLANNERS = ("cem", "mppi")
POLICIES = (*PLANNERS, "random", "none", "scripted")
SIM = RobotMapping.load("sim")


@dataclass(frozen=True)
class PlanDemoOptions:
    trials: int = option(4, "trials (scene seeds) per policy", low=1)
    steps: int = option(30, "10 Hz control steps per trial", low=1)
    seed: int = option(0, "first scene seed; seeds without a clean set-up are skipped", low=0)
    objects: str = option("novel", "object set", choices=tuple(OBJECT_SETS))
    physics: str = option("scene", "scene, or random: every object's mass, friction and centre of mass drawn "
                                   "anew (hidden from the camera, as in `vidpred simulate --physics random`)",
                          choices=PHYSICS)
    success_distance: float = option(0.04, "a trial succeeds if the object ends this close to its goal (m)",
                                     above=0.0)
    policies: tuple[str, ...] = option(POLICIES, "comma-separated policies", choices=POLICIES)
    planner: PlannerOptions = PlannerOptions()

    def __post_init__(self) -> None:
        check(self)
        if not self.policies:
            raise InputError(f"policies must be some of {list(POLICIES)}, got none")


@dataclass
class Trial:
    seed: int
    policy: str
    initial_distance: float
    final_distance: float
    success: bool
    plan_seconds: list[float] = field(default_factory=list)
    plan_costs: list[list[float]] = field(default_factory=list)  # each plan's best cost after each iteration
    frames: np.ndarray | None = None   # (T, H, W, 3) annotated camera images, for the GIF

    def summary(self) -> dict[str, Any]:
        row = asdict(self)
        row.pop("frames")
        row["plan_seconds"] = [round(s, 3) for s in self.plan_seconds]
        row["plan_costs"] = [[round(c, 4) for c in costs] for costs in self.plan_costs]
        return row


def annotate(image: np.ndarray, designated: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Mark the designated pixel (red ring) and the goal (green cross) on a camera image."""
    canvas = Image.fromarray(image)
    draw = ImageDraw.Draw(canvas)
    (u, v), (gu, gv) = designated, goal
    draw.ellipse([u - 3, v - 3, u + 3, v + 3], outline=RED)
    draw.line([gu - 3, gv, gu + 3, gv], fill=GREEN)
    draw.line([gu, gv - 3, gu, gv + 3], fill=GREEN)
    return np.asarray(canvas)


def observe_into(task: PushTask, buffer: ContextBuffer) -> tuple[Frame, int]:
    """Observe the task and feed the frame's image and measured pose to the context buffer."""
    frame = task.observe()
    stamp = round(frame.time_s * 1e9)
    buffer.add_image(stamp, frame.image)
    buffer.streams.add_pose(SIM.state.topic, stamp, frame.tool_position, frame.tool_orientation)
    return frame, stamp


def command_into(task: PushTask, buffer: ContextBuffer, stamp: int, position: np.ndarray) -> None:
    """The commanded pose, as the simulated robot publishes it: stamped with the frame it starts from."""
    buffer.streams.add_pose(SIM.action.topic, stamp, np.asarray(position, np.float64), task.command_orientation)


def new_buffer(core: PredictorCore, period_ns: int) -> ContextBuffer:
    config = core.config
    return ContextBuffer(SIM, config.context_frames, config.image_size, period_ns,
                         Window(period_ns // 4, core.options.bridge_ns))


def scorer(core: PredictorCore, context: Context, goal: Goal, planner: PlannerOptions = PlannerOptions()
           ) -> ScoreFunction:
    """Costs of candidate action sequences from one context, scored by the core like the node's service (over
    ``planner.model_samples`` futures of each, the same draws for every iteration of a plan)."""
    def score(actions: np.ndarray) -> np.ndarray:
        return core.predict(context, PredictRequest(actions.reshape(-1), len(actions), actions.shape[1],
                                                    return_frames=False, goal=goal,
                                                    num_samples=planner.model_samples,
                                                    worst_fraction=planner.worst_fraction)).costs
    return score


def task_goal(task: PushTask, image_size: int) -> Goal:
    """The task's designated and goal pixels (camera, ground truth) in the model's image."""
    camera = task.options.camera
    designated, goal = (p.reshape(-1) for p in task.pixels())
    return camera_goal(designated, goal, None, np.zeros(0), (camera.width, camera.height), image_size, clip=True)


class ClosedLoop:
    """Runs one policy on one task: observe, (re)plan, command, step the physics."""

    def __init__(self, core: PredictorCore, options: PlanDemoOptions):
        self.core, self.options = core, options
        config = core.config
        self.period_ns = round(1e9 / config.frame_rate_hz)
        self.moves = PlanarMoves(WORKSPACE_LOW, WORKSPACE_HIGH, options.planner.max_step)

    def run(self, task: PushTask, policy: str, record: bool = False, progress: str | None = None) -> Trial:
        """``record`` keeps the annotated camera frames (for the GIF); ``progress`` labels a bar on stderr."""
        config, o, planner = self.core.config, self.options, self.options.planner
        buffer = new_buffer(self.core, self.period_ns)
        mpc = VisualMPC(self.moves, dataclasses.replace(planner, method=policy) if policy in PLANNERS else planner,
                        task.seed)
        queue: list[np.ndarray] = []
        frames, plan_seconds, plan_costs = [], [], []
        warm_up = config.context_frames - 1  # held steps that fill the model's context
        for step in tqdm(range(warm_up + o.steps), desc=progress, unit="step", leave=False, disable=progress is None):
            frame, stamp = observe_into(task, buffer)
            commanded = pose_to_vector(task.command_position, task.command_orientation)
            if record and step >= warm_up:
                designated, goal = task.pixels()
                frames.append(annotate(frame.image, designated[0], goal[0]))
            if step < warm_up or policy == "none":
                queue = [commanded]
            elif not queue:
                if policy in PLANNERS:
                    start = time.perf_counter()
                    score = scorer(self.core, buffer.context(stamp, max_age_ns=10**9),
                                   task_goal(task, config.image_size), planner)
                    found = mpc.plan(commanded, score)
                    plan = found.actions
                    plan_seconds.append(time.perf_counter() - start)
                    plan_costs.append(np.minimum.accumulate([best for best, _ in found.cem.iteration_costs]).tolist())
                    mpc.executed(planner.execute_steps)
                elif policy == "random":
                    plan = mpc.random_plan(commanded)
                else:  # scripted: towards the goal along the true direction, stopping on arrival
                    offset = task.goal[:2] - task.object_position()[:2]
                    distance = float(np.linalg.norm(offset))
                    move = offset / max(distance, 1e-9) * min(planner.max_step, distance)
                    plan = self.moves.to_actions(commanded, np.tile(move, (planner.execute_steps, 1)))
                queue = list(plan[:planner.execute_steps])
            action = queue.pop(0)
            command_into(task, buffer, stamp, action[:3])
            # x, y from the plan; the height exactly as commanded (the plan holds it only in float32)
            task.step(np.array([action[0], action[1], task.command_position[2]]))
        final = task.distance_to_goal()
        return Trial(task.seed, policy, task.initial_distance, final, final <= o.success_distance, plan_seconds,
                     plan_costs, np.stack(frames) if record else None)


def run_plan_demo(out: Path, checkpoint: Path | None = None, options: PlanDemoOptions = PlanDemoOptions(),
                  runtime: RuntimeOptions = RuntimeOptions(), progress: bool = False) -> dict[str, Any]:
    """Run every policy on the same trials; writes summary.json and plan_demo.gif under ``out``."""
    checkpoint = assets.model_path(checkpoint)
    start = time.perf_counter()
    fields = {f.name: getattr(runtime, f.name) for f in dataclasses.fields(RuntimeOptions)}
    core = PredictorCore(load_model(checkpoint), ServeOptions(**fields, max_candidate_steps=10**7,
                                                              max_request_seconds=1e9))
    loop = ClosedLoop(core, options)
    task_options = PushTaskOptions(objects=options.objects, physics=options.physics)
    trials: list[Trial] = []
    seed = options.seed
    for trial in range(options.trials):
        first = first_usable_task(seed, task_options)
        seed = first.seed
        for policy in options.policies:
            # The usable set-up found above serves the first policy; the others rebuild the same scene.
            task = first if policy == options.policies[0] else PushTask(seed, task_options)
            try:
                label = f"trial {trial + 1}/{options.trials} {policy}" if progress else None
                trials.append(loop.run(task, policy, record=trial == 0, progress=label))
            finally:
                task.close()
            if progress:
                t = trials[-1]
                tqdm.write(f"seed {seed} {policy:9s} {t.initial_distance * 100:5.1f} cm -> "
                           f"{t.final_distance * 100:5.1f} cm", file=sys.stderr)
        seed += 1
    out = Path(out)
    gif = out / "plan_demo.gif"
    shown = trials[:len(options.policies)]
    write_gif(gif, tile_rows([t.frames for t in shown], scale=2, labels=list(options.policies),
                             captions=[f"step {i + 1} of {len(shown[0].frames)}: red ring the object's point, green "
                                       f"cross its goal" for i in range(len(shown[0].frames))]))
    summary = {
        "model": str(checkpoint), "options": asdict(options), "gif": str(gif), "gif_columns": list(options.policies),
        "policies": {policy: _policy_summary([t for t in trials if t.policy == policy]) for policy in options.policies},
        "trials": [t.summary() for t in trials], "seconds": time.perf_counter() - start,
    }
    atomic_write_text(out / "summary.json", to_text(summary, indent=1) + "\n")
    return summary


def _policy_summary(trials: list[Trial]) -> dict[str, Any]:
    finals = np.array([t.final_distance for t in trials])
    initials = np.array([t.initial_distance for t in trials])
    seconds = [s for t in trials for s in t.plan_seconds]
    row = {"trials": len(trials), "success_rate": float(np.mean([t.success for t in trials])),
           "mean_initial_distance_m": float(initials.mean()), "mean_final_distance_m": float(finals.mean()),
           "mean_improvement_m": float((initials - finals).mean())}
    if seconds:
        # The best cost found by each iteration, averaged over the plans: how fast the search gets there
        # (a search that ran out of time keeps its best for the iterations it did not run).
        iterations = max(len(c) for t in trials for c in t.plan_costs)
        costs = [c + c[-1:] * (iterations - len(c)) for t in trials for c in t.plan_costs]
        row.update(replans=len(seconds), plan_seconds_mean=float(np.mean(seconds)),
                   plan_seconds_median=float(np.median(seconds)),
                   best_cost_by_iteration=[float(v) for v in np.mean(costs, axis=0)] if costs else [])
    return row


def plan_demo_table(summary: dict[str, Any]) -> str:
    lines = [f"{'policy':10s} {'success':>8s} {'start cm':>9s} {'final cm':>9s} {'plan s':>7s}"]
    for policy, row in summary["policies"].items():
        plan = f"{row['plan_seconds_mean']:7.2f}" if "plan_seconds_mean" in row else f"{'-':>7s}"
        lines.append(f"{policy:10s} {row['success_rate']:8.0%} {row['mean_initial_distance_m'] * 100:9.1f} "
                     f"{row['mean_final_distance_m'] * 100:9.1f} {plan}")
    return "\n".join(lines)
