"""A model whose weights are broken answers NaN: eval and counterfactuals refuse it instead of scoring it,
and every JSON the commands print is strict (no NaN or Infinity)."""

import json
from pathlib import Path

import pytest
import torch

from vidpred_ros import assets
from vidpred_ros.apps.counterfactuals import CounterfactualOptions, run_counterfactuals
from vidpred_ros.cli import main
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model, save_checkpoint
from vidpred_ros.sim.record import SimulationOptions
from vidpred_ros.typed_json import to_text


@pytest.fixture
def broken(tmp_path: Path) -> Path:
    model = load_model(assets.model_path(None))
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.mul_(1e30)
    path = tmp_path / "broken.safetensors"
    save_checkpoint(path, model)
    return path


def test_eval_refuses_a_model_that_answers_nan(broken: Path, tmp_path: Path, capsys) -> None:
    shards = tmp_path / "shards"
    assert main(["bag2shards", str(assets.sample_bag("novel")), "--out", str(shards), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["eval", "--checkpoint", str(broken), "--data", str(shards), "--json", "--quiet"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1, captured
    assert f"{broken} on {shards}" in captured.err and "non-finite values (NaN or infinite)" in captured.err


def test_counterfactuals_refuse_a_model_that_answers_nan(broken: Path) -> None:
    simulation = SimulationOptions(pushes=1, objects="novel", seed=1, image_size="80x64", num_objects=4)
    with pytest.raises(InputError, match=rf"{broken}: the model's predicted frames hold \d+ non-finite"):
        run_counterfactuals(simulation, CounterfactualOptions(model=str(broken), horizon=10), progress=False)


def test_printed_json_is_strict() -> None:
    text = to_text({"psnr": [float("nan"), 1.5], "ratio": float("inf"), "nested": {"x": -float("inf")}})
    assert json.loads(text, parse_constant=lambda name: pytest.fail(f"bare {name}")) == {
        "psnr": [None, 1.5], "ratio": None, "nested": {"x": None}}
