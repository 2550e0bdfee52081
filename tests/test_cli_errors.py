"""Bad values at the command line: one line, exit 2, and nothing written (issue 12's cases)."""

from __future__ import annotations

import json

import pytest

from gazedrive.cli import main


def test_absurd_collect_noise_is_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["collect", "--episodes", "1", "--noise", "1e308", "--out", str(out)]) == 2
    assert "noise must be a number in [0, 10]" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("seed", ["-1", "2147483648"])
def test_drive_refuses_a_seed_outside_the_track_range(tmp_path, capsys, seed):
    assert main(["drive", "--model", str(tmp_path), "--seed", seed, "--max-steps", "5"]) == 2
    err = capsys.readouterr().err
    assert "--seed must be a track seed" in err and err.count("\n") == 1


def test_train_on_a_missing_dataset_creates_no_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "driver", "--data", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "not a gazedrive dataset" in capsys.readouterr().err
    assert not out.exists()


def test_a_run_config_that_is_not_an_object_is_named(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps([1, 2]))
    assert main(["train", "driver", "--out", str(run), "--resume"]) == 2
    assert "must be a JSON object, got list" in capsys.readouterr().err
    assert main(["export", str(run), "--out", str(tmp_path / "m.onnx")]) == 2
    assert "must be a JSON object, got list" in capsys.readouterr().err


def test_export_writes_nothing_when_its_check_fails(
    tiny_dataset, tmp_path_factory, tmp_path, capsys
):
    from test_train_support import salmaps_dataset, trained

    run = trained("model1", salmaps_dataset(tiny_dataset, tmp_path_factory), tmp_path_factory)
    out = tmp_path / "m.onnx"
    assert main(["export", str(run), "--out", str(out), "--tolerance", "-1"]) == 2
    assert "--tolerance must be a finite number" in capsys.readouterr().err
    assert main(["export", str(run), "--out", str(out), "--tolerance", "0"]) == 2
    assert "nothing written" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".tmp-*"))
