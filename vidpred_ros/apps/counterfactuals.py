"""`vidpred counterfactuals`: what the simulated scene really does under the counterfactual actions.

`vidpred eval` asks a model what happens when the robot holds its last commanded pose ("zero") or
goes 1.5 times as far as recorded ("scale:1.5"), from the first frames of a push, and measures how
far its prediction moves from the last context frame (motion energy). The simulator can answer the
question itself: each push is played once per action set, the same up to the last context frame and
the action set's commands after it. The motion energy of those true frames is what a perfect model
would score; the model's predictions from the same context are scored against them too (PSNR).

With ``physics_draws`` K, each push is also played K more times under its recorded commands, every
object's mass and friction drawn again as the last context frame is seen (``PushScene.
redraw_mass_and_friction``: nothing moves, so the context is the same to the byte). These are other
futures of the same past: how far they spread is the outcome's own uncertainty, which a stochastic
model's samples should match window by window, and the best of them against the recorded future is what
a perfect sampler would score, the pixel mean of them what a perfect single prediction would.

Every push starts a fresh scene, the push that `vidpred simulate --pushes-per-scene 1` records with the
same options, and is simulated again from the start for each action set: PyBullet is deterministic
from a fresh world, but its saved states do not restore these objects' contacts exactly (resting
objects moved by millimetres after a restore).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from vidpred_ros.assets import model_path
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.model.network import Predictor
from vidpred_ros.options import check, option
from vidpred_ros.pictures.counterfactual import COUNTERFACTUALS, predict_sequences
from vidpred_ros.robot.preprocess import crop_and_resize, to_model_input
from vidpred_ros.robot.vectors import counterfactual, pose_to_vector
from vidpred_ros.sim.record import SceneJob, SimulationOptions, map_in_order, simulate_scene
from vidpred_ros.sim.scene import Frame, PushScene
from vidpred_ros.train.claims import Target
from vidpred_ros.train.metrics import QUOTED_STEP, best_mean_worst, motion_energy, psnr, relative_motion, spearman


@dataclass(frozen=True)
class CounterfactualOptions:
    start: int = option(0, "first context frame within each motion (0: the window `vidpred eval` scores)", low=0)
    horizon: int = option(18, "steps played and predicted", low=QUOTED_STEP)
    model: str | None = option(None, "checkpoint to score against the true futures: a .safetensors file "
                                     "or a shipped name (default: cdna_small)")
    physics_draws: int = option(0, "futures per push under the recorded commands with every object's mass and "
                                   "friction drawn again at the last context frame: the outcome's own spread", low=0)
    samples: int = option(100, "futures a stochastic model imagines per push beside the physics draws", low=1)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class Window:
    """One push's context and true futures at the model's size, with the recorded state and commands."""

    futures: dict[str, np.ndarray]   # action set -> (context + horizon, S, S, 3) uint8, the context shared
    states: np.ndarray               # (context + horizon, 5) measured poses of the recorded push
    actions: np.ndarray              # (context + horizon - 1, 5) commanded poses of the recorded push
    #: (physics_draws, horizon, S, S, 3) uint8: the recorded commands' futures under redrawn mass and friction
    outcomes: np.ndarray | None = None


@dataclass(frozen=True)
class MotionEnergy:
    per_step: dict[str, tuple[float, ...]]   # action set -> mean |frame - last context frame|, per step
    relative: dict[str, float]               # action set -> its energy at QUOTED_STEP over the recorded actions'


@dataclass(frozen=True)
class CounterfactualReport:
    pushes: int                              # motions long enough for start + context + horizon
    start: int
    horizon: int
    checkpoint: str
    physics: MotionEnergy                    # the simulator's true futures
    model: MotionEnergy                      # the model's predictions from the same context
    psnr: dict[str, tuple[float, ...]]       # action set -> the model's PSNR against the true future
    copy_psnr: dict[str, tuple[float, ...]]  # ... of the last context frame
    outcomes: OutcomeSpread | None = None    # with physics_draws
    targets: tuple[Target, ...] = ()         # a stochastic model's samples against the outcomes' spread


@dataclass(frozen=True)
class OutcomeSpread:
    """The recorded commands' true futures under other mass and friction, and the model's samples beside them.
    Per step, averaged over the pushes; distances are RMS over the pixels, in [0, 1] units."""

    draws: int
    spread: tuple[float, ...]            # the true futures' (recorded and redrawn) distance from their mean
    mean_future_psnr: tuple[float, ...]  # the pixel mean of the redrawn futures against the recorded one
    best_psnr: tuple[float, ...]         # the best redrawn future (by its mean over the steps) against it
    samples: int                         # the model's futures per push (1: a deterministic model)
    model_spread: tuple[float, ...]      # the model's samples' distance from their mean
    model_psnr: dict[str, tuple[float, ...]]  # "best", "mean", "worst" of the samples against the recorded future
    #: Spearman's correlation over the pushes, at QUOTED_STEP, of the model's spread and the truth's: above 0,
    #: the samples differ where the outcome is uncertain and agree where it is not (NaN: one sample).
    spread_correlation: float


def play_counterfactual(scene: PushScene, waypoints: np.ndarray, kind: str, last: int, horizon: int) -> list[Frame]:
    """The motion as recorded up to frame ``last``, then ``horizon`` steps of action set ``kind``.

    Frame t is seen before command t runs, so command t is the action from frame t to t + 1, frame
    ``last`` looks the same under every action set, and the origin of the action sets is the command
    before it (as in ``robot.vectors.counterfactual_origin``). A motion too short is recorded as it is.
    """
    end = last + horizon + 1  # the last command runs after the last frame is seen: it changes no image
    if len(waypoints) < end:
        return scene.record(waypoints)
    return scene.record(np.concatenate([waypoints[:last],
                                        counterfactual(kind, waypoints[last:end], waypoints[last - 1])]))


def play_redrawn(scene: PushScene, waypoints: np.ndarray, last: int, horizon: int, rng: np.random.Generator
                 ) -> list[Frame]:
    """The recorded motion up to frame ``last`` + ``horizon``, every object's mass and friction drawn again
    from ``rng`` just before frame ``last`` is seen: the frames up to it are the recording's, the physics
    after it another draw's."""
    frames = scene.record(waypoints[:last])
    scene.redraw_mass_and_friction(rng)
    return frames + scene.record(waypoints[last:last + horizon + 1])


def push_window(job: SceneJob, start: int, context: int, horizon: int, size: int, physics_draws: int = 0
                ) -> Window | None:
    """The true futures of a one-push scene under every action set, and ``physics_draws`` more under the
    recorded one with other mass and friction; None if its motion is too short."""
    last = start + context - 1
    played = {}
    for kind in COUNTERFACTUALS:
        [record] = simulate_scene(job, partial(play_counterfactual, kind=kind, last=last, horizon=horizon))
        played[kind] = record.frames[start:last + horizon + 1]
        if len(played[kind]) < context + horizon:
            return None
    outcomes = []
    for draw in range(1, physics_draws + 1):
        rng = np.random.default_rng([job.seed, job.scene_index, draw, 2])
        [record] = simulate_scene(job, partial(play_redrawn, last=last, horizon=horizon, rng=rng))
        outcomes.append(np.stack([crop_and_resize(f.image, size) for f in record.frames[last + 1:last + horizon + 1]]))
    recorded = played["recorded"]
    return Window({kind: np.stack([crop_and_resize(f.image, size) for f in frames]) for kind, frames in played.items()},
                  np.stack([pose_to_vector(f.tool_position, f.tool_orientation) for f in recorded]),
                  np.stack([pose_to_vector(f.command_position, f.command_orientation) for f in recorded[:-1]]),
                  np.stack(outcomes) if outcomes else None)


def energy_report(last: torch.Tensor, futures: dict[str, torch.Tensor]) -> MotionEnergy:
    """``last`` (N, 1, C, H, W): the last context frame, shared by every action set; ``futures``: action
    set -> (N, T, C, H, W) in [0, 1]."""
    per_step = {kind: tuple(motion_energy(last, f).mean(0).tolist()) for kind, f in futures.items()}
    return MotionEnergy(per_step, relative_motion(per_step))


def run_counterfactuals(simulation: SimulationOptions, options: CounterfactualOptions = CounterfactualOptions(),
                        progress: bool = True) -> CounterfactualReport:
    checkpoint = model_path(options.model)
    model = load_model(checkpoint, "cpu")
    context, size = model.config.context_frames, model.config.image_size
    play = partial(push_window, start=options.start, context=context, horizon=options.horizon, size=size,
                   physics_draws=options.physics_draws)
    jobs = dataclasses.replace(simulation, pushes_per_scene=1).scene_jobs()
    windows: list[Window] = []
    with tqdm(total=simulation.pushes, unit="push", desc="counterfactuals", disable=not progress) as bar:
        for window in map_in_order(play, jobs, simulation.workers):
            windows += [window] if window is not None else []
            bar.update()
    if not windows:
        raise InputError(f"no motion of {simulation.pushes} is {options.start} + {context} + {options.horizon} "
                         f"frames long; ask for a smaller --start or --horizon")
    last = torch.from_numpy(to_model_input(np.stack([w.futures["recorded"][context - 1:context] for w in windows])))
    true = {kind: torch.from_numpy(to_model_input(np.stack([w.futures[kind][context:] for w in windows])))
            for kind in COUNTERFACTUALS}
    predicted = {kind: [] for kind in COUNTERFACTUALS}
    for w in windows:
        try:
            prediction = predict_sequences(model, w.futures["recorded"], w.states, w.actions, COUNTERFACTUALS,
                                           options.horizon).prediction
        except InputError as error:  # a model that answers NaN
            raise InputError(f"{checkpoint}: {error}") from None
        for kind, frames in zip(COUNTERFACTUALS, prediction.frames.float().clamp(0, 1), strict=True):
            predicted[kind].append(frames)
    predicted_frames = {kind: torch.stack(p) for kind, p in predicted.items()}
    copy = last.expand_as(true["recorded"])
    outcomes = outcome_spread(model, windows, options) if options.physics_draws else None
    return CounterfactualReport(
        len(windows), options.start, options.horizon, str(checkpoint),
        energy_report(last, true), energy_report(last, predicted_frames),
        {kind: tuple(psnr(f, true[kind]).mean(0).tolist()) for kind, f in predicted_frames.items()},
        {kind: tuple(psnr(copy, f).mean(0).tolist()) for kind, f in true.items()},
        outcomes, tuple(spread_targets(outcomes)) if outcomes is not None else ())


def spread_targets(o: OutcomeSpread) -> list[Target]:
    """A stochastic model's samples should spread where the simulator's futures of the same past do, and
    about as far (within a factor of 2) at QUOTED_STEP."""
    if o.samples < 2:
        return []
    at = min(QUOTED_STEP, len(o.spread)) - 1
    ratio = o.model_spread[at] / max(o.spread[at], 1e-12)
    return [Target(f"samples spread where the true futures do: Spearman over the pushes of their spread and the "
                   f"truth's at step {at + 1}", o.spread_correlation, 0.3, o.spread_correlation >= 0.3),
            Target(f"samples spread as far as the true futures at step {at + 1}: the smaller of the two spreads "
                   f"over the larger (model {o.model_spread[at]:.4f}, truth {o.spread[at]:.4f})",
                   min(ratio, 1 / max(ratio, 1e-12)), 0.5, 0.5 <= ratio <= 2.0)]


def _rms_from_mean(futures: torch.Tensor) -> torch.Tensor:
    """(N, K, T, C, H, W) K futures of each of N pushes -> (N, T) their RMS distance from their mean."""
    return (futures - futures.mean(dim=1, keepdim=True)).square().mean(dim=(1, 3, 4, 5)).sqrt()


@torch.no_grad()
def outcome_spread(model: Predictor, windows: list[Window], options: CounterfactualOptions) -> OutcomeSpread:
    """The true futures' spread under redrawn physics beside the model's samples' (``options.samples`` for a
    stochastic model, seeded by the push's place in the list)."""
    context = model.config.context_frames
    recorded = torch.from_numpy(to_model_input(np.stack([w.futures["recorded"][context:] for w in windows])))
    redrawn = torch.from_numpy(to_model_input(np.stack([w.outcomes for w in windows])))  # (N, K, T, C, H, W)
    true_spread = _rms_from_mean(torch.cat([recorded[:, None], redrawn], dim=1))
    samples = options.samples if model.config.stochastic else 1
    imagined = torch.stack([predict_sequences(model, w.futures["recorded"], w.states, w.actions, ("recorded",),
                                              options.horizon, samples, seed=n).prediction.frames.float().clamp(0, 1)
                            for n, w in enumerate(windows)])  # (N, S, T, C, H, W)
    model_spread = _rms_from_mean(imagined)
    scores = psnr(imagined, recorded[:, None])  # (N, S, T)
    at = min(QUOTED_STEP, options.horizon) - 1
    return OutcomeSpread(
        options.physics_draws, _per_step_rms(true_spread), tuple(psnr(redrawn.mean(dim=1), recorded).mean(0).tolist()),
        tuple(best_mean_worst(psnr(redrawn, recorded[:, None]))["best"].mean(0).tolist()), samples,
        _per_step_rms(model_spread), {k: tuple(v.mean(0).tolist()) for k, v in best_mean_worst(scores).items()},
        spearman(model_spread[:, at], true_spread[:, at]) if samples > 1 and len(windows) > 1 else float("nan"))


def _per_step_rms(distances: torch.Tensor) -> tuple[float, ...]:
    """(N, T) RMS distances of N pushes -> (T,) their RMS over the pushes."""
    return tuple(distances.square().mean(dim=0).sqrt().tolist())


def counterfactual_table(report: CounterfactualReport) -> str:
    """Motion energy at QUOTED_STEP relative to the recorded actions, and PSNR at QUOTED_STEP, per action set."""
    at = QUOTED_STEP - 1
    lines = [f"{report.pushes} pushes from frame {report.start}, step {QUOTED_STEP} ({Path(report.checkpoint).name})",
             f"{'action set':<12}{'true motion':>12}{'predicted':>11}{'model dB':>10}{'copy dB':>9}"]
    for kind in COUNTERFACTUALS:
        lines.append(f"{kind:<12}{report.physics.relative[kind]:>12.2f}{report.model.relative[kind]:>11.2f}"
                     f"{report.psnr[kind][at]:>10.2f}{report.copy_psnr[kind][at]:>9.2f}")
    o = report.outcomes
    if o is not None:
        lines += ["", f"the recorded commands under {o.draws} other draws of mass and friction, step {QUOTED_STEP}:",
                  f"  true futures: spread {o.spread[at]:.4f}; their mean {o.mean_future_psnr[at]:.2f} dB, the best "
                  f"of {o.draws} {o.best_psnr[at]:.2f} dB against the recorded future",
                  f"  model, {o.samples} sample{'s' if o.samples > 1 else ''}: spread {o.model_spread[at]:.4f}; "
                  f"best {o.model_psnr['best'][at]:.2f} dB, mean {o.model_psnr['mean'][at]:.2f}; its spread "
                  f"against the truth's over the pushes: Spearman {o.spread_correlation:.2f}"]
    lines += [t.line() for t in report.targets]
    return "\n".join(lines)
