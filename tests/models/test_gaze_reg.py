"""GABRIL-style gaze regularisation (``--fusion gaze-reg``, issue 28.3): the loss worked by
hand, its gradient reaching the driver's convolutions, and a tiny training run through the
CLI that drives from raw frames with no extra parameters."""

from __future__ import annotations

import json
import math

import pytest
import torch

from fixtures.training import QUICK, salmaps_dataset
from gazedrive.models.driver import Driver, DriverConfig
from gazedrive.models.io import ATTENTION_FILE
from gazedrive.models.losses import activation_map, gaze_reg_loss
from gazedrive.models.pipeline import Pipeline
from gazedrive.train.config import resolve_config

E = math.e


def two_by_two() -> torch.Tensor:
    # Two channels; |ch0| + |ch1| = [[1 + 1, |-1| + 0], [0, 0]] = [[2, 1], [0, 0]].
    return torch.tensor([[[[1.0, -1.0], [0.0, 0.0]], [[1.0, 0.0], [0.0, 0.0]]]])


def test_activation_map_by_hand():
    # β = 1: softmax of [2, 1, 0, 0] ∝ [e², e, 1, 1]; min–max: [(e² − 1), (e − 1), 0, 0] / (e² − 1)
    # = [1, 1/(e + 1), 0, 0]. Same size as the target: no upsampling.
    got = activation_map(two_by_two(), (2, 2), beta=1.0)
    torch.testing.assert_close(got, torch.tensor([[[1.0, 1 / (E + 1)], [0.0, 0.0]]]))
    # β = 2: exp([1, 0.5, 0, 0]) → [1, (e^0.5 − 1)/(e − 1), 0, 0] = [1, 1/(e^0.5 + 1), 0, 0].
    got = activation_map(two_by_two(), (2, 2), beta=2.0)
    torch.testing.assert_close(got, torch.tensor([[[1.0, 1 / (E**0.5 + 1)], [0.0, 0.0]]]))
    # All cells equal (dead activations): no hottest pixel, a 0 map rather than 0 / 0.
    assert torch.equal(activation_map(torch.zeros(1, 3, 2, 2), (2, 2)), torch.zeros(1, 2, 2))
    with pytest.raises(ValueError, match="beta"):
        activation_map(two_by_two(), (2, 2), beta=0.0)
    with pytest.raises(ValueError, match=r"\(N, C, h, w\)"):
        activation_map(torch.zeros(2, 2, 2), (2, 2))


def test_activation_map_upsamples_the_hot_cell_to_the_gaze_size():
    features = torch.zeros(2, 64, 5, 5)
    features[0, :, 1, 3] = 1.0  # frame 0: one hot cell; 64 channels sum to 64, /β → e^1.28
    features[1, :4, 4, 0] = 10.0
    got = activation_map(features, (96, 96))
    assert got.shape == (2, 96, 96)
    assert got.amin(dim=(1, 2)).tolist() == [0.0, 0.0]
    assert got.amax(dim=(1, 2)).tolist() == pytest.approx([1.0, 1.0])
    # Cell (row 1, col 3) of 5 covers rows 19.2–38.4 and columns 57.6–76.8 of 96.
    row, col = divmod(int(got[0].argmax()), 96)
    assert 19 <= row <= 38 and 57 <= col <= 77
    row, col = divmod(int(got[1].argmax()), 96)
    assert row >= 76 and col <= 19


def test_gaze_reg_loss_by_hand():
    features = two_by_two()
    # Map M = [1, 1/(e + 1), 0, 0] (β = 1, above); gaze G = [1, 0, 0, 0]:
    # mean of squares = (0 + (1/(e + 1))² + 0 + 0) / 4 = 0.07233 / 4 = 0.018083.
    gaze = torch.tensor([[[1.0, 0.0], [0.0, 0.0]]])
    expected = (1 / (E + 1)) ** 2 / 4
    assert expected == pytest.approx(0.018083, abs=1e-6)
    assert gaze_reg_loss(features, gaze, beta=1.0).item() == pytest.approx(expected, rel=1e-6)
    # G is divided by its peak: a map of peak 3 gives the same loss.
    assert gaze_reg_loss(features, 3 * gaze, beta=1.0).item() == pytest.approx(expected, rel=1e-6)
    # G = [0, 1, 0, 0]: ((1 − 0)² + (1/(e + 1) − 1)² + 0 + 0) / 4 = (1 + (e/(e + 1))²) / 4.
    other = torch.tensor([[[0.0, 1.0], [0.0, 0.0]]])
    expected_other = (1 + (E / (E + 1)) ** 2) / 4
    assert gaze_reg_loss(features, other, beta=1.0).item() == pytest.approx(expected_other)
    # Per sample, and a frame without gaze (all-zero map) adds 0.
    both = gaze_reg_loss(
        features.repeat(3, 1, 1, 1),
        torch.stack([gaze[0], other[0], torch.zeros(2, 2)]),
        beta=1.0,
        reduction="none",
    )
    assert both.tolist() == pytest.approx([expected, expected_other, 0.0], rel=1e-6)
    with pytest.raises(ValueError, match="gaze must be"):
        gaze_reg_loss(features, torch.zeros(2, 2, 2))


def test_the_loss_reaches_every_convolution_and_pulls_the_features_to_the_gaze():
    torch.manual_seed(0)
    driver = Driver(DriverConfig())
    x = torch.rand(2, 3, 96, 96)
    gaze = torch.zeros(2, 96, 96)
    gaze[:, 10:40, 50:90] = 1.0  # the gaze upper right
    loss = gaze_reg_loss(driver.predict(x).features, gaze, beta=1.0)
    loss.backward()
    for i, conv in enumerate(driver.convs):
        assert conv.weight.grad is not None and conv.weight.grad.abs().sum() > 0, f"conv {i}"
    # The FC layers are after the map: the regulariser alone gives them nothing.
    assert all(fc.weight.grad is None for fc in driver.fcs) and driver.head.weight.grad is None
    # Descending it lowers it: the gradient points the right way.
    optimizer = torch.optim.Adam(driver.convs.parameters(), lr=3e-3)
    for _ in range(8):
        optimizer.zero_grad()
        step = gaze_reg_loss(driver.predict(x).features, gaze, beta=1.0)
        step.backward()
        optimizer.step()
    assert gaze_reg_loss(driver.predict(x).features, gaze, beta=1.0).item() < 0.7 * loss.item()


def test_a_gaze_reg_driver_trains_through_the_cli_and_drives_raw(
    tiny_dataset, tmp_path_factory, tmp_path
):
    data = salmaps_dataset(tiny_dataset, tmp_path_factory)
    run = tmp_path / "run"
    from gazedrive.cli import main

    assert (
        main(
            [
                "train",
                "driver",
                "--data",
                str(data),
                "--out",
                str(run),
                "--input",
                "gaze",
                "--fusion",
                "gaze-reg",
                "--gaze-reg-weight",
                "5",
                "--epochs",
                "1",
                "--batch-size",
                "64",
                *QUICK,
            ]
        )
        == 0
    )
    config = json.loads((run / "config.json").read_text())
    assert (config["fusion"], config["gaze_reg_weight"], config["gaze_reg_beta"]) == (
        "gaze-reg",
        5.0,
        50.0,
    )
    last = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()][-1]
    assert last["val_gaze_reg_loss"] > 0 and math.isfinite(last["val_gaze_reg_loss"])
    # The objective is the action MSE (eq. 4, the mean of the three) + λ · the regulariser.
    mse = sum(last[f"val_mse_{a}"] for a in ("steer", "gas", "brake")) / 3
    assert last["val_loss"] == pytest.approx(mse + 5 * last["val_gaze_reg_loss"], rel=1e-4)
    # Training only: the pipeline is the raw-frame driver, with Model1's very parameters.
    pipeline = Pipeline.from_run(run)
    assert pipeline.kind == "raw" and not (run / ATTENTION_FILE).exists()
    assert pipeline.driver.convs[0].in_channels == 3
    plain = Driver(DriverConfig(speed_input=pipeline.driver.config.speed_input))
    assert pipeline.driver.state_dict().keys() == plain.state_dict().keys()
    with pytest.raises(ValueError, match="gaze_reg_beta"):
        resolve_config("driver", str(data), input="gaze", fusion="gaze-reg", gaze_reg_beta=0.0)
