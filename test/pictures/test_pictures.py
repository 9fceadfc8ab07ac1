"""Pictures read without the terminal: labels and captions drawn into the frames, marker colours kept."""

from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from vidpred_ros.model.config import ModelConfig
from vidpred_ros.model.network import build_model
from vidpred_ros.pictures.counterfactual import column_label, predict_sequences
from vidpred_ros.pictures.gif import GREEN, LABEL_HEIGHT, RED, tile_rows, write_gif


def test_columns_are_labelled_and_every_frame_says_what_it_is() -> None:
    rows = [np.full((3, 8, 8, 3), 90, np.uint8) for _ in range(2)]
    plain = tile_rows(rows, scale=4)
    canvas = tile_rows(rows, scale=4, labels=["ground truth", "predicted"], captions=["context", "step 1", "step 2"])
    assert canvas.shape[1] == plain.shape[1] + 2 * LABEL_HEIGHT and canvas.shape[2] == plain.shape[2]
    column = plain.shape[2] // 2
    header = canvas[0, :LABEL_HEIGHT]
    for i in range(2):  # ink in each column's label
        assert (header[:, i * column:(i + 1) * column] < 128).any()
    np.testing.assert_array_equal(canvas[:, LABEL_HEIGHT:-LABEL_HEIGHT], plain)
    footers = canvas[:, -LABEL_HEIGHT:]
    assert not np.array_equal(footers[1], footers[2]) and (footers[0] < 128).any()


def test_a_gif_keeps_the_marker_colours_exactly(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (2, 64, 64, 3), dtype=np.uint8)  # far more than 256 colours
    marked = []
    for frame in frames:
        image = Image.fromarray(frame)
        draw = ImageDraw.Draw(image)
        draw.line([10, 20, 16, 20], fill=GREEN)
        draw.ellipse([30, 30, 36, 36], outline=RED)
        marked.append(np.asarray(image))
    write_gif(tmp_path / "marks.gif", np.stack(marked))
    gif = Image.open(tmp_path / "marks.gif")
    for index in range(2):
        gif.seek(index)
        decoded = np.asarray(gif.convert("RGB"))
        assert (decoded[20, 10:17] == GREEN).all() and (decoded[30:37, 30:37] == RED).all(axis=-1).any()


def test_predict_shows_a_stochastic_models_samples_side_by_side() -> None:
    torch.manual_seed(0)
    model = build_model(ModelConfig.for_name("cdna-sv2p", "small", image_size=16)).eval()
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (8, 16, 16, 3), dtype=np.uint8)
    states, actions = rng.normal(size=(8, 5)), rng.normal(size=(7, 5))
    picture = predict_sequences(model, images, states, actions, ("recorded", "zero"), 5, samples=3, seed=1)
    assert picture.prediction.samples == 3
    assert picture.labels[:7] == ["ground truth"] + [f"{column_label(kind)}, sample {n}"
                                                     for kind in ("recorded", "zero") for n in (1, 2, 3)]
    assert not np.array_equal(picture.rows[1], picture.rows[2])  # two samples of the recorded actions
    again = predict_sequences(model, images, states, actions, ("recorded", "zero"), 5, samples=3, seed=1)
    assert all(np.array_equal(a, b) for a, b in zip(picture.rows, again.rows, strict=True))
    deterministic = build_model(ModelConfig.for_name("cdna", "small", image_size=16)).eval()
    single = predict_sequences(deterministic, images, states, actions, ("recorded",), 5, samples=3)
    assert single.prediction.samples == 1 and single.labels[1] == column_label("recorded")
