"""`vidpred calibrate-int8`: the ranges written into the checkpoint, and int8 measured beside fp32."""

import dataclasses
from pathlib import Path

import pytest

from vidpred_ros.cli import main
from vidpred_ros.data.dataset import ShardDataset
from vidpred_ros.model.checkpoint import load_model, save_checkpoint
from vidpred_ros.model.network import build_model
from vidpred_ros.train.calibrate import CalibrationOptions, calibrate_checkpoint
from vidpred_ros.train.config import TrainConfig
from vidpred_ros.train.loop import model_config_for

TINY = (8, 8, 16, 16, 32, 16, 8)


@pytest.fixture
def checkpoint(tiny_shards: Path, tmp_path: Path) -> Path:
    """A fresh tiny CDNA with the shards' vectors and normalisation."""
    config = model_config_for(TrainConfig(model="cdna", preset="small"), ShardDataset(tiny_shards, 6))
    path = tmp_path / "model.safetensors"
    save_checkpoint(path, build_model(dataclasses.replace(config, lstm_sizes=TINY)))
    return path


def test_calibrate_int8_writes_the_ranges_and_measures_them_on_held_out_pushes(tiny_shards, checkpoint) -> None:
    out = checkpoint.with_name("int8.safetensors")
    report = calibrate_checkpoint(checkpoint, tiny_shards, out, test=tiny_shards,
                                  options=CalibrationOptions(windows=6, horizon=4, batch_size=4))
    assert report.layers == 13 and report.windows == 6 and report.test_sequences == 8
    assert len(report.psnr_int8) == 4 and min(report.psnr_int8_vs_fp32) > 30
    drops = [a - b for a, b in zip(report.psnr_fp32, report.psnr_int8, strict=True)]
    assert report.largest_drop_db == pytest.approx(max(drops))
    assert load_model(out).int8_ranges is not None and load_model(checkpoint).int8_ranges is None


def test_calibrate_int8_names_data_too_short_to_calibrate_on(tiny_shards, checkpoint, capsys) -> None:
    assert main(["calibrate-int8", "--checkpoint", str(checkpoint), "--data", str(tiny_shards),
                 "--horizon", "500"]) == 2
    assert f"{tiny_shards}: no episode of at least 502 frames" in capsys.readouterr().err
    assert load_model(checkpoint).int8_ranges is None  # nothing written
