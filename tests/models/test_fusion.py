"""How attention enters a driver (issue 15): the fusion variants train, drive through the
same pipeline in PyTorch and ONNX, and their losses match values worked by hand."""

from __future__ import annotations

import math

import numpy as np
import onnxruntime as ort
import pytest
import torch

from fixtures.training import salmaps_dataset, trained
from gazedrive.data.reader import DatasetReader
from gazedrive.models.attention import attention_map
from gazedrive.models.driver import Driver, DriverConfig, gaze_dropout
from gazedrive.models.export import export_onnx
from gazedrive.models.io import ATTENTION_FILE
from gazedrive.models.losses import coverage_loss, gaze_keep
from gazedrive.models.pipeline import Pipeline
from gazedrive.train.config import resolve_config
from gazedrive.train.loop import fit
from gazedrive.train.tasks import driver_input, make_task, precompute_attention

# --- by hand ----------------------------------------------------------------------------


def test_coverage_loss_by_hand():
    # Gaze 4×4 → 2×2 by block means: [[1, 0], [0, 0]] before normalising → G = [1, 0, 0, 0].
    gaze = torch.zeros(1, 4, 4)
    gaze[0, :2, :2] = 0.5
    logits = torch.tensor([[[math.log(2.0), 0.0], [0.0, 0.0]]])  # softmax: [2, 1, 1, 1] / 5
    # KL(G ‖ A) = 1 · log(1 / 0.4) (the zero entries of G add nothing).
    expected = math.log(1 / 0.4)
    assert coverage_loss(logits, gaze).item() == pytest.approx(expected, rel=1e-6)
    # A spread gaze: G = [0.5, 0.5, 0, 0] → 0.5·log(0.5/0.4) + 0.5·log(0.5/0.2).
    gaze[0, :2, 2:] = 0.5
    spread = 0.5 * math.log(0.5 / 0.4) + 0.5 * math.log(0.5 / 0.2)
    assert coverage_loss(logits, gaze).item() == pytest.approx(spread, rel=1e-6)
    # No gaze → 0; a perfect cover → 0.
    assert coverage_loss(logits, torch.zeros(1, 4, 4)).item() == 0.0
    assert coverage_loss(torch.zeros(1, 2, 2), torch.ones(1, 4, 4)).item() == pytest.approx(
        0, abs=1e-7
    )
    both = coverage_loss(logits.repeat(2, 1, 1), torch.stack([gaze[0], gaze[0] * 0]), "none")
    assert both.tolist() == pytest.approx([spread, 0.0], rel=1e-6)


def test_gaze_keep_by_hand():
    gaze = torch.tensor([[[0.0, 2.0], [1.0, 0.0]]])
    keep = gaze_keep(gaze, 0.3)
    assert keep.shape == (1, 1, 2, 2)
    assert keep.flatten().tolist() == pytest.approx([0.3, 1.0, 0.65, 0.3])
    assert torch.equal(gaze_keep(torch.zeros(1, 2, 2), 0.3), torch.ones(1, 1, 2, 2))
    with pytest.raises(ValueError, match="keep_min"):
        gaze_keep(gaze, 0.0)


def test_gaze_dropout_keeps_with_the_map_and_rescales():
    x = torch.full((2000, 1, 2, 2), 3.0)
    keep = torch.tensor([[[[1.0, 0.5], [0.25, 0.25]]]]).expand(2000, 1, 2, 2)
    torch.manual_seed(0)
    out = gaze_dropout(x, keep)
    # Kept activations are divided by their keep probability; the rest are 0.
    for (i, j), p in {(0, 0): 1.0, (0, 1): 0.5, (1, 0): 0.25}.items():
        values = out[:, 0, i, j]
        assert set(values.unique().tolist()) <= {0.0, 3.0 / p}
        assert (values > 0).float().mean().item() == pytest.approx(p, abs=0.04)
        assert values.mean().item() == pytest.approx(3.0, rel=0.12)  # unbiased
    # A finer map is area-resampled to the activations' side.
    fine = torch.ones(1, 1, 4, 4)
    fine[..., :2, 2:] = 0.5
    torch.manual_seed(1)
    assert torch.equal(
        gaze_dropout(torch.ones(1, 8, 2, 2)[:, :, :1, :1], fine[..., :1, :1]),
        torch.ones(1, 8, 1, 1),
    )


def test_two_streams_with_equal_towers_and_a_blank_map_are_one_stream():
    torch.manual_seed(0)
    one = Driver(DriverConfig())
    two = Driver(DriverConfig(frame_channels=6, two_stream=True))
    two.convs.load_state_dict(one.convs.state_dict())
    two.convs_b.load_state_dict(one.convs.state_dict())
    for name in ("fcs", "head"):
        getattr(two, name).load_state_dict(getattr(one, name).state_dict())
    x = torch.rand(3, 3, 96, 96)
    with torch.no_grad():
        torch.testing.assert_close(two(torch.cat([x, x], 1)), one(x), atol=1e-6, rtol=0)


def test_salfcn_map_is_its_density_over_its_peak():
    # A 2×2 log density with probabilities 0.4, 0.3, 0.2, 0.1 → map 1, 0.75, 0.5, 0.25 (no
    # upsampling at the same size); the floor lifts it to α + (1 − α)·map.
    density = torch.tensor([[[0.4, 0.3], [0.2, 0.1]]])
    got = attention_map("salfcn", density.log(), (2, 2))[0, 0]
    torch.testing.assert_close(got, torch.tensor([[1.0, 0.75], [0.5, 0.25]]))
    lifted = attention_map("salfcn", density.log(), (2, 2), floor=0.2)[0, 0]
    torch.testing.assert_close(lifted, 0.2 + 0.8 * got)
    with pytest.raises(ValueError, match="salfcn needs --salfcn"):
        resolve_config("driver", "d", input="salfcn")


def test_fusion_options_are_checked():
    with pytest.raises(ValueError, match="needs a map"):
        resolve_config("driver", "d", fusion="floor")
    with pytest.raises(ValueError, match="input gaze"):
        resolve_config("driver", "d", input="gaze", history=2)
    with pytest.raises(ValueError, match="frame_channels"):
        DriverConfig(frame_channels=6)


# --- trained on the tiny dataset -------------------------------------------------------


@pytest.fixture(scope="module")
def data(tiny_dataset, tmp_path_factory):
    return salmaps_dataset(tiny_dataset, tmp_path_factory)


VARIANTS = [
    ("floor", "roadsal"),
    ("channel", "roadsal"),
    # Beyond the paper's fusions, slow (the default suite's 10 minutes): -m slow runs them.
    pytest.param("two-stream", "autotasksal", marks=pytest.mark.slow),
    ("multiply", "salfcn"),
    ("coverage-loss", "gaze"),
    pytest.param("gaze-dropout", "roadsal", marks=pytest.mark.slow),
]


def train_variant(data, tmp_path_factory, fusion: str, source: str):
    maps = {
        "roadsal": {"roadsal": str(trained("roadsal", data, tmp_path_factory))},
        "autotasksal": {"net1": str(trained("net1", data, tmp_path_factory))},
        "salfcn": {"salfcn": str(trained("salfcn", data, tmp_path_factory))},
        "gaze": {},
    }[source]
    config = resolve_config(
        "driver", str(data), epochs=1, batch_size=64, input=source, fusion=fusion, **maps
    )
    run = tmp_path_factory.mktemp(f"fusion_{fusion}") / "run"
    fit(config, run, progress=False)
    return run, config


@pytest.mark.parametrize("fusion,source", VARIANTS)
def test_each_fusion_trains_and_drives_the_same_in_onnx(
    data, tmp_path_factory, tmp_path, fusion, source
):
    run, config = train_variant(data, tmp_path_factory, fusion, source)
    pipeline = Pipeline.from_run(run)
    training_only = fusion in ("coverage-loss", "gaze-dropout")
    assert pipeline.kind == ("raw" if training_only else source)
    assert (run / ATTENTION_FILE).is_file() != training_only  # no map needed to drive
    channels = {"channel": 4, "two-stream": 3}.get(fusion, 3)
    assert pipeline.driver.convs[0].in_channels == channels
    assert (pipeline.driver.convs_b is not None) == (fusion == "two-stream")

    frames = DatasetReader(data).load_frames(4)[::10].copy()
    if not training_only:  # what training fed the driver is what the pipeline computes
        task = make_task(config)
        batch = {"frames": torch.from_numpy(frames.copy())}
        batch["frames"][:, -12:] = 0  # the loader zeroes the HUD rows
        batch["attn"] = precompute_attention(task.attention, batch["frames"], 64)
        with torch.no_grad():
            trained_on = driver_input(batch, source, task.floor, fusion)
            seen = pipeline.model_input(torch.from_numpy(frames))
        torch.testing.assert_close(trained_on, seen, atol=1e-5, rtol=0)

    export_onnx(pipeline, tmp_path / "f.onnx")
    session = ort.InferenceSession(str(tmp_path / "f.onnx"), providers=["CPUExecutionProvider"])
    got = session.run(None, {"frames": frames})[0]
    assert np.abs(got - pipeline.act(frames)).max() <= 1e-4


def test_coverage_loss_is_logged_and_pulls_the_head_toward_the_gaze(data, tmp_path_factory):
    import json

    run, _ = train_variant(data, tmp_path_factory, "coverage-loss", "gaze")
    epochs = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    last = [e for e in epochs if "val_coverage_loss" in e][-1]
    assert math.isfinite(last["val_coverage_loss"]) and last["val_coverage_loss"] > 0
    assert "val_mse_steer" in last
