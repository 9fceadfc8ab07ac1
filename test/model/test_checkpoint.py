"""Checkpoints rebuild the model from the file alone, and bad files give clear errors."""

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

from vidpred_ros.errors import InputError
from vidpred_ros.model import ModelConfig, build_model
from vidpred_ros.model.checkpoint import CONFIG_KEY, load_model, read_metadata, save_checkpoint


@pytest.mark.parametrize("name", ["cdna", "dna-gen", "stp-noskip", "copy"])
def test_round_trip_rebuilds_identical_model(tmp_path: Path, name: str) -> None:
    config = ModelConfig.for_name(name, "small", image_size=16, state_mean=(1, 0, 0, 0, 2))
    model = build_model(config).eval()
    path = tmp_path / "ckpt.safetensors"
    save_checkpoint(path, model, extra={"step": "12"})
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt.safetensors"]  # no temporary file left
    loaded = load_model(path)
    assert loaded.config == config
    assert read_metadata(path)["step"] == "12"
    frames, states, actions = torch.rand(2, 4, 3, 16, 16), torch.randn(2, 4, 5), torch.randn(2, 3, 5)
    assert torch.equal(loaded(frames, states, actions).frames, model(frames, states, actions).frames)


def test_bad_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        load_model(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 64)
    with pytest.raises(InputError, match="junk.safetensors is not a readable safetensors file"):
        load_model(junk)
    bare = tmp_path / "bare.safetensors"
    save_file({"w": torch.zeros(1)}, str(bare))
    with pytest.raises(InputError, match=f"no '{CONFIG_KEY}'"):
        load_model(bare)
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16))
    wrong = tmp_path / "wrong.safetensors"
    other = ModelConfig.for_name("dna", "small", image_size=16)
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(wrong),
              metadata={CONFIG_KEY: other.to_json()})
    with pytest.raises(InputError, match="does not match its config"):
        load_model(wrong)
    bad_config = tmp_path / "badconfig.safetensors"
    save_file({"w": torch.zeros(1)}, str(bad_config), metadata={CONFIG_KEY: json.dumps({"kind": "vae"})})
    with pytest.raises(InputError, match=r"badconfig.safetensors: model config: kind must be one of \[.*\], got 'vae'"):
        load_model(bad_config)


@pytest.mark.parametrize("change,message", [
    ({"lstm_sizes": "abc"}, r"model config.lstm_sizes must be a list, got 'abc'"),
    ({"lstm_sizes": [4096] * 7}, "lstm_sizes must be at most 1024, got 4096"),
    ({"lstm_sizes": [1024] * 7}, r"tensor \S+ has shape \(.*\), the config needs"),
    ({"image_size": 32768}, "image_size must be at most 512, got 32768"),
    ({"frame_rate_hz": 0}, "frame_rate_hz must be above 0.0, got 0.0"),
    ({"use_state": "yes"}, "model config.use_state must be true or false"),
])
def test_checkpoint_headers_are_checked_before_anything_is_allocated(tmp_path: Path, change: dict,
                                                                      message: str) -> None:
    """A 1.3 MB file claiming a huge model is refused in milliseconds, without building that model."""
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16))
    header = json.loads(model.config.to_json())
    path = tmp_path / "lying.safetensors"
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(path),
              metadata={CONFIG_KEY: json.dumps({**header, **change})})
    with pytest.raises(InputError, match=message):
        load_model(path)


def test_non_finite_weights_are_refused(tmp_path: Path) -> None:
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16))
    with torch.no_grad():
        model.enc3.weight[0, 0] = float("nan")
    save_checkpoint(tmp_path / "nan.safetensors", model)
    with pytest.raises(InputError, match="tensor enc3.weight holds non-finite values"):
        load_model(tmp_path / "nan.safetensors")


def test_headers_nested_too_deep_or_too_large_and_weights_of_another_dtype_are_refused(tmp_path: Path) -> None:
    model = build_model(ModelConfig.for_name("cdna", "small", image_size=16))
    tensors = {k: v.contiguous() for k, v in model.state_dict().items()}
    header = json.loads(model.config.to_json())
    for name, text, message in (
            ("deep", json.dumps({**header, "state_names": "x"})[:-1] + ', "deep": ' + "[" * 30_000 + "]" * 30_000
             + "}", "model config nests JSON deeper than 4 levels"),
            ("large", json.dumps({**header, "padding": "x" * 100_000}), r"model config is \d+ bytes of JSON, over")):
        path = tmp_path / f"{name}.safetensors"
        save_file(tensors, str(path), metadata={CONFIG_KEY: text})
        with pytest.raises(InputError, match=message):
            load_model(path)
    doubled = tmp_path / "float64.safetensors"
    save_file({k: v.double() for k, v in tensors.items()}, str(doubled), metadata={CONFIG_KEY: model.config.to_json()})
    with pytest.raises(InputError, match=r"tensor \S+ is F64, the model's weights are F32"):
        load_model(doubled)
