"""The command line: JSON output, figures present, clear errors with exit code 2."""

import json
from pathlib import Path

import pytest
from PIL import Image

from vidpred_ros.cli import main


def run_json(capsys, *argv: str) -> dict:
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_info_reports_parameters_and_flops(capsys) -> None:
    info = run_json(capsys, "info", "--model", "cdna", "--preset", "paper")
    assert 8.2e6 < info["parameters"] < 8.4e6
    assert info["gflop_per_frame"] == pytest.approx(3.5, rel=0.02)
    copy = run_json(capsys, "info", "--model", "copy", "--preset", "small")
    assert copy["parameters"] == 0 and copy["macs_per_frame"] == 0


def test_bench_prints_throughput_and_reference(capsys) -> None:
    result = run_json(capsys, "bench", "--model", "dna", "--preset", "small", "--candidates", "2",
                      "--horizon", "2", "--warmup", "0", "--repeats", "1")
    for key in ("frames_per_s", "achieved_gflops", "conv5x5_gflops", "ratio_to_conv5x5", "shared_speedup"):
        assert result[key] > 0, key


def test_demo_writes_an_animated_gif(capsys, tmp_path: Path) -> None:
    out = tmp_path / "demo.gif"
    result = run_json(capsys, "demo", "--out", str(out), "--horizon", "3")
    assert result["gif"] == str(out)
    with Image.open(out) as gif:
        assert gif.n_frames == 3
        assert gif.size[0] > 5 * gif.size[1] // 2  # five columns side by side


def test_bad_model_name_exits_2_with_a_clear_message(capsys) -> None:
    assert main(["info", "--model", "vae"]) == 2
    assert "unknown model 'vae'" in capsys.readouterr().err
