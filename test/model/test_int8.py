"""int8 inference: oneDNN's quantized convolutions against the float ones, calibration, checkpoints, fallbacks.

oneDNN runs these kernels on any x86 CPU (emulated without VNNI), so the numbers are checked everywhere;
only the speed needs VNNI or AMX, and that is the benchmarks' business.
"""

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file

from vidpred_ros.errors import InputError
from vidpred_ros.model import ModelConfig, build_model
from vidpred_ros.model.checkpoint import INT8_KEY, load_model, read_metadata, save_checkpoint
from vidpred_ros.model.int8 import ACTIVATION_LEVELS, Int8Conv2d, calibrate, quantize
from vidpred_ros.model.layers import GateConv

TINY = (8, 8, 16, 16, 32, 16, 8)


def _tiny() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_model(ModelConfig.for_name("cdna", "small", lstm_sizes=TINY, image_size=16)).eval()


def _rollout_inputs(config: ModelConfig, count: int = 6, horizon: int = 4, seed: int = 1) -> tuple:
    generator = torch.Generator().manual_seed(seed)
    k = config.context_frames
    frames = torch.rand(k, 3, 16, 16, generator=generator)
    states = torch.tensor(config.state_mean) + torch.randn(k, config.state_dim, generator=generator)
    context_actions = torch.randn(k - 1, config.action_dim, generator=generator)
    actions = torch.randn(count, horizon, config.action_dim, generator=generator)
    return frames, states, context_actions, actions


@pytest.mark.parametrize("kernel, stride", [(5, 1), (3, 2), (1, 1)])
def test_an_int8_convolution_is_the_float_one_within_the_rounding_bound(kernel: int, stride: int) -> None:
    """Inputs rounded to x_scale / 2 and weights to w_scale / 2 (per output channel) bound the error by
    sum |w| x_scale / 2 + |x| w_scale / 2 + x_scale w_scale / 4 over each output's taps."""
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(12, 20, kernel, stride=stride, padding=kernel // 2)
    x = (torch.randn(3, 12, 9, 9) * 2).contiguous(memory_format=torch.channels_last)
    low, high = float(x.min()), float(x.max())
    int8 = Int8Conv2d(conv, low, high)
    out, expected = int8(x), conv(x)
    ones = torch.ones_like(conv.weight)
    w_scale = int8.w_scales[:, None, None, None]

    def taps(values, weight):
        return F.conv2d(values, weight, None, conv.stride, conv.padding)

    bound = (taps(torch.ones_like(x), conv.weight.abs()) * int8.x_scale / 2 + taps(x.abs(), ones * w_scale / 2)
             + taps(torch.ones_like(x), ones * w_scale * int8.x_scale / 4))
    error = (out - expected).abs()
    assert out.dtype == torch.float32 and out.shape == expected.shape
    assert bool((error <= bound * 1.01 + 1e-5).all()), float((error - bound).max())
    assert float(error.max()) > 0  # it really ran in int8
    # 2 % of the largest output with 8-bit activations, twice that with the 7 bits of a CPU without VNNI.
    assert float(error.max()) < 0.02 * ACTIVATION_LEVELS / int8.levels * float(expected.abs().max())


def test_the_gate_convolution_keeps_its_forget_bias_in_int8() -> None:
    torch.manual_seed(0)
    gates = GateConv(6, 4, 5, forget_bias=1.0)
    x = torch.rand(2, 10, 8, 8).contiguous(memory_format=torch.channels_last)
    out = Int8Conv2d(gates, 0.0, 1.0)(x)
    torch.testing.assert_close(out, gates(x), rtol=0, atol=0.03)
    plain = F.conv2d(x, gates.weight, gates.bias, padding=2)
    assert float((gates(x) - plain)[:, 8:12].mean()) == pytest.approx(1.0)  # the forget bias
    torch.testing.assert_close(gates(x)[:, 4:8], 2 * plain[:, 4:8])  # j doubled: tanh(j) = 2 sigmoid(2 j) - 1


def test_calibration_sees_every_convolution_that_runs_and_covers_its_inputs() -> None:
    model = _tiny()
    inputs = _rollout_inputs(model.config)
    ranges = calibrate(model, lambda m: m.rollout(*inputs))
    convolutions = {name for name, module in model.named_modules() if type(module) in (torch.nn.Conv2d, GateConv)}
    # The resize-convolutions' 3x3 layers are never called as modules: their weights feed a transposed kernel.
    assert set(ranges) == convolutions - {"enc4.conv", "enc5.conv", "enc6.conv"}
    assert ranges["enc0"][0] >= 0 and ranges["enc0"][1] <= 1  # the image
    assert all(low <= high for low, high in ranges.values())
    assert not any(module._forward_pre_hooks for module in model.modules())  # hooks removed


def test_a_quantized_model_predicts_what_the_float_model_does_and_leaves_it_alone() -> None:
    model = _tiny()
    before = {name: value.clone() for name, value in model.state_dict().items()}
    inputs = _rollout_inputs(model.config)
    int8 = quantize(model, calibrate(model, lambda m: m.rollout(*inputs)))
    assert isinstance(int8.lstm1.gates, Int8Conv2d) and not isinstance(model.lstm1.gates, Int8Conv2d)
    torch.testing.assert_close(int8.state_dict(), before, rtol=0, atol=0)  # saves as the float model
    exact, coarse = model.rollout(*inputs), int8.rollout(*inputs)
    mse = float((exact.frames - coarse.frames).square().mean())
    assert 0 < mse and 10 * np.log10(1 / mse) > 40  # dB: frames within 1 % of the fp32 ones
    assert float((exact.states - coarse.states).abs().max()) == 0  # the state head is a linear layer, kept fp32
    with pytest.raises(InputError, match="no convolution at"):
        quantize(model, {"lstm9.gates": (0.0, 1.0)})


def test_calibration_travels_in_the_checkpoint_and_int8_is_taken_only_where_native(tmp_path, monkeypatch) -> None:
    model = _tiny()
    inputs = _rollout_inputs(model.config)
    path = tmp_path / "m.safetensors"
    save_checkpoint(path, model)
    monkeypatch.setattr("vidpred_ros.model.device.native_int8", lambda device: True)
    with pytest.warns(UserWarning, match="no int8 calibration"):
        plain = load_model(path, precision="int8")
    assert plain.int8_ranges is None and not isinstance(plain.lstm1.gates, Int8Conv2d)

    model.int8_ranges = calibrate(model, lambda m: m.rollout(*inputs))
    save_checkpoint(path, model)
    assert json.loads(read_metadata(path)[INT8_KEY])["lstm1.gates"] == list(model.int8_ranges["lstm1.gates"])
    int8 = load_model(path, precision="int8")
    assert isinstance(int8.lstm1.gates, Int8Conv2d) and int8.int8_ranges == model.int8_ranges
    torch.testing.assert_close(int8.rollout(*inputs).frames, quantize(model, model.int8_ranges).rollout(*inputs).frames,
                               rtol=0, atol=0)
    assert not isinstance(load_model(path).lstm1.gates, Int8Conv2d)  # fp32 unless asked

    monkeypatch.setattr("vidpred_ros.model.device.native_int8", lambda device: False)  # a CPU without VNNI/AMX
    with pytest.warns(UserWarning, match="has no native int8"):
        fallback = load_model(path, precision="int8")
    assert not isinstance(fallback.lstm1.gates, Int8Conv2d)


@pytest.mark.parametrize("header, problem", [("[1, 2]", "is not"), ('{"enc0": [1.0]}', "is not"),
                                             ('{"enc0": [2.0, 1.0]}', "range"), ('{"enc0": [0, NaN]}', "range")])
def test_a_broken_calibration_is_refused_naming_the_file(tmp_path, header: str, problem: str) -> None:
    path = tmp_path / "m.safetensors"
    save_checkpoint(path, _tiny())
    metadata = {**read_metadata(path), INT8_KEY: header}
    save_file(load_file(path), path, metadata=metadata)
    with pytest.raises(InputError, match=f"{path}.*{INT8_KEY}.*{problem}"):
        load_model(path)
