"""Training on a small real dataset (collect + salmaps) lowers every model's validation loss.

The runs are shared with the pipeline tests (trained once per process by
``fixtures.training.trained``); epoch 0 of metrics.jsonl is the untrained model.
"""

from __future__ import annotations

import json

import pytest

from fixtures.training import metrics, salmaps_dataset, trained
from gazedrive.errors import GazedriveError
from gazedrive.models.io import load_extra, load_model
from gazedrive.train.config import resolve_config
from gazedrive.train.loop import fit


@pytest.fixture(scope="module")
def data(tiny_dataset, tmp_path_factory):
    return salmaps_dataset(tiny_dataset, tmp_path_factory)


def test_roadsal_learns_the_saliency_maps(data, tmp_path_factory):
    rows = metrics(trained("roadsal", data, tmp_path_factory))
    start, end = rows[0]["val_loss"], min(r["val_loss"] for r in rows)
    # An untrained RoadSal's map is unrelated to the target (cosine ≈ 0); trained, the
    # cosine to the held-out episode's maps passes 0.6.
    assert abs(start) < 0.3
    assert end < -0.6


def test_model1_learns_to_drive(data, tmp_path_factory):
    rows = metrics(trained("model1", data, tmp_path_factory))
    assert min(r["val_loss"] for r in rows[1:]) < 0.6 * rows[0]["val_loss"]
    assert {"val_mse_steer", "val_mse_gas", "val_mse_brake"} <= set(rows[-1])


def test_model2_learns_on_roadsal_inputs(data, tmp_path_factory):
    rows = metrics(trained("model2", data, tmp_path_factory))
    assert min(r["val_loss"] for r in rows[1:]) < 0.8 * rows[0]["val_loss"]


def test_net1_drops_pixels_while_net2_still_drives(data, tmp_path_factory):
    rows = metrics(trained("net1", data, tmp_path_factory))
    first, last = rows[0], rows[-1]
    assert first["val_kept"] > 0.95  # it starts by keeping (almost) every pixel
    assert last["val_kept"] < first["val_kept"] - 0.2
    assert min(r["val_loss"] for r in rows[1:]) < first["val_loss"]
    # Stated factor: frozen Net2's action MSE on Net1's inputs stays within 1.5× of its MSE
    # on raw frames (Model1's validation MSE).
    assert last["val_loss2"] <= 1.5 * last["net2_raw_mse"]


def test_model3_learns_on_net1_inputs(data, tmp_path_factory):
    rows = metrics(trained("model3", data, tmp_path_factory))
    assert min(r["val_loss"] for r in rows[1:]) < 0.8 * rows[0]["val_loss"]


def test_run_folder_layout(data, tmp_path_factory):
    run = trained("model2", data, tmp_path_factory)
    names = sorted(p.name for p in run.iterdir())
    assert names == [
        "attention.safetensors",
        "checkpoint",
        "config.json",
        "metrics.jsonl",
        "weights.safetensors",
    ]
    config = json.loads((run / "config.json").read_text())
    assert config["task"] == "driver" and config["input"] == "roadsal" and config["seed"] == 0
    assert config["model"]["parameters"] == 297_041
    assert config["roadsal_floor"] == 0.0 and config["hud_rows"] == 12
    assert not set(config["episodes"]["fit"] + config["episodes"]["val"]) & {4}  # test split
    rows = metrics(run)
    assert [r["epoch"] for r in rows] == list(range(len(rows)))
    best = min(rows, key=lambda r: r["val_loss"])
    assert load_extra(run / "weights.safetensors")["epoch"] == best["epoch"]  # best on validation
    assert (
        sorted(p.name for p in (run / "checkpoint").iterdir())[-1]
        == f"epoch_{len(rows) - 1:04d}.safetensors"
    )
    assert type(load_model(run / "attention.safetensors")).__name__ == "RoadSal"


def test_existing_run_needs_resume_or_overwrite(data, tmp_path_factory):
    run = trained("model1", data, tmp_path_factory)
    config = resolve_config("driver", str(data), epochs=1)
    with pytest.raises(GazedriveError, match="--resume"):
        fit(config, run, progress=False)


def test_wrong_attention_run_is_named(data, tmp_path_factory, tmp_path):
    model1 = trained("model1", data, tmp_path_factory)
    config = resolve_config("driver", str(data), epochs=1, input="roadsal", roadsal=str(model1))
    with pytest.raises(GazedriveError, match=r"weights\.safetensors: holds a Driver"):
        fit(config, tmp_path / "run", progress=False)


def test_cli_reports_a_bad_dataset_in_one_line(tmp_path, capsys):
    from gazedrive.cli import main as cli_main

    code = cli_main(
        ["train", "driver", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "run")]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert "nope: not a gazedrive dataset" in err and len(err.strip().splitlines()) == 1
