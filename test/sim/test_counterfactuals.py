"""The simulator's true counterfactual futures: the recorded context, then each action set played for real."""

from functools import partial

import numpy as np
import pytest
import torch

from vidpred_ros.apps.counterfactuals import (
    QUOTED_STEP,
    CounterfactualOptions,
    counterfactual_table,
    energy_report,
    play_counterfactual,
    play_redrawn,
    push_window,
    run_counterfactuals,
)
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import save_checkpoint
from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import build_model
from vidpred_ros.robot.preprocess import crop_and_resize
from vidpred_ros.sim.camera import CameraSetup
from vidpred_ros.sim.record import SceneJob, SimulationOptions, simulate_scene
from vidpred_ros.sim.scene import RANDOM_FRICTION, RANDOM_MASS_KG, PushScene, SceneOptions

SMALL = SceneOptions(num_objects=5, camera=CameraSetup(width=80, height=64))


def test_true_futures_share_the_recorded_context_and_holding_keeps_the_scene_still() -> None:
    start = 3  # frames into the motion: the window starts there
    windows = [push_window(SceneJob(seed=3, scene_index=i, first_push=i, pushes=1, options=SMALL), start, 2,
                           QUOTED_STEP, 32) for i in range(2)]
    for i, window in enumerate(windows):
        [plain] = simulate_scene(SceneJob(seed=3, scene_index=i, first_push=i, pushes=1, options=SMALL))
        expected = np.stack([crop_and_resize(f.image, 32) for f in plain.frames[start:start + 2 + QUOTED_STEP]])
        np.testing.assert_array_equal(window.futures["recorded"], expected)  # the recording, frame for frame
        for future in window.futures.values():
            np.testing.assert_array_equal(future[:2], expected[:2])
        commands = np.array([f.command_position for f in plain.frames])
        np.testing.assert_allclose(window.actions[:, :3], commands[start:start + 1 + QUOTED_STEP], atol=1e-6)
    frames = {kind: torch.from_numpy(np.stack([w.futures[kind] for w in windows])).permute(0, 1, 4, 2, 3) / 255.0
              for kind in windows[0].futures}
    energy = energy_report(frames["recorded"][:, 1:2], {kind: f[:, 2:] for kind, f in frames.items()})
    # Holding the last commanded pose moves the scene far less than the push, going further moves it more.
    assert energy.relative["recorded"] == 1.0
    assert energy.relative["zero"] < 0.3 < 1.1 < energy.relative["scale:1.5"]


def test_zero_holds_the_command_before_the_last_context_frame() -> None:
    job = SceneJob(seed=3, scene_index=0, first_push=0, pushes=1, options=SMALL)
    [held] = simulate_scene(job, partial(play_counterfactual, kind="zero", last=5, horizon=QUOTED_STEP))
    [plain] = simulate_scene(job)
    commands = np.array([f.command_position for f in held.frames])
    assert len(held.frames) == 5 + QUOTED_STEP + 1
    np.testing.assert_array_equal(commands[:5], [f.command_position for f in plain.frames[:5]])
    np.testing.assert_array_equal(commands[5:], np.repeat(commands[4:5], QUOTED_STEP + 1, axis=0))
    tool = np.array([f.tool_position for f in held.frames])
    # The arm comes to rest where it was sent (it lags its command by up to a few cm while moving).
    assert np.linalg.norm(tool[-1] - tool[-2]) < 1e-3


def test_motion_energy_is_the_mean_change_from_the_last_context_frame() -> None:
    frames = torch.zeros(2, 2 + QUOTED_STEP, 3, 4, 4)
    frames[:, 2:] = torch.linspace(0.05, 0.5, QUOTED_STEP)[None, :, None, None, None]
    frames[1, 1] = 0.1  # the last context frame of the second sequence
    still = frames.clone()
    still[:, 2:] = still[:, 1:2]
    energy = energy_report(frames[:, 1:2], {"recorded": frames[:, 2:], "zero": still[:, 2:]})
    expected = (torch.linspace(0.05, 0.5, QUOTED_STEP) + (torch.linspace(0.05, 0.5, QUOTED_STEP) - 0.1).abs()) / 2
    np.testing.assert_allclose(energy.per_step["recorded"], expected.numpy(), rtol=1e-6)
    assert energy.per_step["zero"] == (0.0,) * QUOTED_STEP and energy.relative == {"recorded": 1.0, "zero": 0.0}


def test_the_report_scores_the_shipped_model_against_the_true_futures() -> None:
    simulation = SimulationOptions(pushes=1, objects="novel", seed=1, image_size="80x64", num_objects=4)
    report = run_counterfactuals(simulation, CounterfactualOptions(horizon=QUOTED_STEP), progress=False)
    assert report.pushes == 1 and set(report.psnr) == {"recorded", "zero", "scale:1.5"} and report.outcomes is None
    assert report.targets == ()
    assert all(len(v) == QUOTED_STEP for v in (*report.psnr.values(), *report.physics.per_step.values()))
    assert report.physics.relative["zero"] < 0.3
    # Copying the last frame is the true "zero" future, nearly: far better than any other action set's copy.
    assert report.copy_psnr["zero"][QUOTED_STEP - 1] > report.copy_psnr["recorded"][QUOTED_STEP - 1] + 10
    assert "true motion" in counterfactual_table(report)
    with pytest.raises(InputError, match="--start"):
        run_counterfactuals(simulation, CounterfactualOptions(start=60, horizon=QUOTED_STEP), progress=False)


def test_redrawn_mass_and_friction_move_nothing_until_the_push_goes_on() -> None:
    scene = PushScene(3, SMALL)
    try:
        before = scene.observe()
        drawn = scene.redraw_mass_and_friction(np.random.default_rng(0))
        after = scene.observe()
        np.testing.assert_array_equal(after.image, before.image)
        np.testing.assert_array_equal(after.object_positions, before.object_positions)
        for body, physics in zip(scene.object_ids, drawn, strict=True):
            info = scene.client.getDynamicsInfo(body, -1)
            assert info[0] == pytest.approx(physics.mass_kg) and info[1] == pytest.approx(physics.friction)
            assert RANDOM_MASS_KG[0] <= physics.mass_kg <= RANDOM_MASS_KG[1]
            assert RANDOM_FRICTION[0] <= physics.friction <= RANDOM_FRICTION[1]
            assert physics.com_offset_m == pytest.approx(info[3])  # the centre of mass stays
    finally:
        scene.close()


def test_other_draws_of_the_physics_are_other_futures_of_the_same_context() -> None:
    last, parted = 4, []
    for i in range(2):
        job = SceneJob(seed=3, scene_index=i, first_push=i, pushes=1, options=SMALL)
        [plain] = simulate_scene(job)
        redrawn = [simulate_scene(job, partial(play_redrawn, last=last, horizon=QUOTED_STEP,
                                               rng=np.random.default_rng([i, d])))[0] for d in (1, 2, 1)]
        for record in redrawn:
            assert len(record.frames) == last + QUOTED_STEP + 1
            for seen, recorded in zip(record.frames[:last + 1], plain.frames[:last + 1], strict=True):
                np.testing.assert_array_equal(seen.image, recorded.image)  # the context, to the byte
            np.testing.assert_array_equal([f.command_position for f in record.frames],
                                          [f.command_position for f in plain.frames[:last + QUOTED_STEP + 1]])
        np.testing.assert_array_equal(redrawn[2].frames[-1].image, redrawn[0].frames[-1].image)  # seeded
        parted.append(max(np.abs(r.frames[-1].object_positions - plain.frames[last + QUOTED_STEP].object_positions)
                          .max() for r in redrawn))
    # The push touches objects in both scenes: its outcome depends on what the camera cannot see.
    assert min(parted) > 0.01  # objects end centimetres apart


def test_the_spread_report_sets_a_stochastic_models_samples_beside_the_truths(tmp_path) -> None:
    torch.manual_seed(0)
    checkpoint = tmp_path / "sv2p.safetensors"
    save_checkpoint(checkpoint, build_model(ModelConfig.for_name("cdna-sv2p", "small", image_size=32,
                                                                 posterior_frames=2 + QUOTED_STEP)))
    simulation = SimulationOptions(pushes=2, objects="novel", seed=1, image_size="80x64", num_objects=4,
                                   physics="random")
    options = CounterfactualOptions(horizon=QUOTED_STEP, model=str(checkpoint), physics_draws=2, samples=4)
    report = run_counterfactuals(simulation, options, progress=False)
    o = report.outcomes
    assert o.draws == 2 and o.samples == 4 and report.pushes == 2
    assert all(len(v) == QUOTED_STEP for v in (o.spread, o.mean_future_psnr, o.best_psnr, o.model_spread,
                                               *o.model_psnr.values()))
    assert max(o.spread) > 0 and min(o.model_spread) > 0  # an untrained latent still moves the samples
    assert all(b >= m >= w for b, m, w in zip(o.model_psnr["best"], o.model_psnr["mean"], o.model_psnr["worst"],
                                              strict=True))
    assert -1 <= o.spread_correlation <= 1
    assert "draws of mass and friction" in counterfactual_table(report)
    correlation, ratio = report.targets
    assert correlation.value == o.spread_correlation and correlation.met == (o.spread_correlation >= 0.3)
    step = QUOTED_STEP - 1
    assert ratio.value == pytest.approx(min(o.model_spread[step], o.spread[step]) /
                                        max(o.model_spread[step], o.spread[step]))
    assert "(target 0.5)" in counterfactual_table(report)
