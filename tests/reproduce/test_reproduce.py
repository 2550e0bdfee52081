"""End to end: `gazedrive reproduce --scale test` drives every stage on a tiny configuration."""

from __future__ import annotations

import json
import math

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from gazedrive.cli import main


def _finite_numbers(obj) -> list[float]:
    if isinstance(obj, dict):
        return [x for v in obj.values() for x in _finite_numbers(v)]
    if isinstance(obj, list):
        return [x for v in obj for x in _finite_numbers(v)]
    if isinstance(obj, float):
        return [obj]
    return []


def test_reproduce_test_scale_runs_every_stage_and_resumes(tmp_path, capsys):
    out = tmp_path / "repro"
    assert main(["reproduce", "--scale", "test", "--out", str(out)]) == 0
    results = json.loads((out / "eval" / "results.json").read_text())
    assert set(results["offline"]["table"]) == {"Model1", "Model2", "Model3"}
    assert set(results["saliency"]["models"]) == {"RoadSal", "Net1", "SalFCN"}
    drivers = {"Oracle", "Model1", "Model2", "Model3", "Model1 speed+DAgger"}
    assert drivers <= set(results["closed_loop"]["drivers"])
    numbers = _finite_numbers(results)
    assert numbers and all(math.isfinite(x) for x in numbers)
    report = (out / "report" / "report.md").read_text()
    sections = (
        "Table 1",
        "Saliency metrics",
        "Closed-loop",
        "DAgger",
        "Training curves",
        "look at",
    )
    for section in sections:
        assert section in report
    assert "SalFCN" in report and "the mean training map on" in report  # beats it or not
    # CarRacing's protocol beside the intervals: mean ± std over the drives of results.json.
    oracle = results["closed_loop"]["drivers"]["Oracle"]
    rewards = np.array([d["reward"] for d in oracle["drives"]])
    assert oracle["per_seed"][0]["reward_std"] == pytest.approx(rewards.std())
    assert (
        f"| Oracle | {rewards.mean():.1f} | {rewards.mean():.1f} ± {rewards.std():.1f} |" in report
    )
    for figure in ("mse.png", "closed_loop.png", "dagger.png", "training.png", "attention.png"):
        assert (out / "report" / "figures" / figure).stat().st_size > 1000
    html = (out / "report" / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 5
    # The best driver's drive of the first held-out track, as H.264, in the report.
    best = json.loads((out / "report" / "best_drive.json").read_text())
    assert (best["driver"], best["section"], best["track_seed"]) == (
        "Model1 speed+DAgger",
        "driving",
        900000,
    )
    assert best["video"] == "best_drive.mp4" and best["steps"] <= 40  # test scale: 40 steps
    reader = imageio_ffmpeg.read_frames(str(out / "report" / "best_drive.mp4"))
    meta = next(reader)
    assert meta["codec"] == "h264" and meta["fps"] == 25.0
    assert meta["size"] == ((96 * 2 + 2) * 3, 96 * 3 + 18)  # frame | overlay, speed strip
    assert sum(1 for _ in reader) == best["frames"] == -(-best["steps"] // 2)
    assert "[▶ best_drive.mp4](best_drive.mp4)" in report and "track 900000" in report
    assert html.count("<video") == 1 and "data:video/mp4;base64," in html
    # Table 1's numbers in the report are the computed ones.
    m1 = results["offline"]["table"]["Model1"]["ci"]["mean"]["mean"]
    assert f"{m1:.5f}" in report
    # A second run finds every stage complete and redoes nothing, also with another number
    # of simulator workers (a speed setting, in no stage's hash).
    capsys.readouterr()
    assert main(["reproduce", "--scale", "test", "--out", str(out), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert err.count("skipped (complete") == 15 and "running" not in err
    timings = json.loads((out / "timings.json").read_text())
    assert all(t["skipped"] for t in timings.values())
    # Adding an attention driver's driving section runs its two stages and evaluate →
    # report again, nothing of the paper's training.
    args = ["reproduce", "--scale", "test", "--out", str(out), "--driving-models", "model1,model3"]
    assert main(args) == 0
    err = capsys.readouterr().err
    ran = {
        line.split("]")[1].split(" running")[0].strip()
        for line in err.splitlines()
        if "running" in line
    }
    assert ran == {
        "train model3_speed seed 0",
        "dagger model3_dagger seed 0",
        "evaluate",
        "video",
        "report",
    }
    results = json.loads((out / "eval" / "results.json").read_text())
    assert "Model3 speed+DAgger" in results["closed_loop"]["drivers"]
    # The same closed loop on ONNX Runtime fp32: each run checked within 1e-5 of torch's
    # actions, then its 40-step drives land on the same tiles as torch's. No sizes given:
    # evaluate takes the reproduction's (reproduce.json: the test scale's 1 track, 40 steps).
    capsys.readouterr()
    assert main(["evaluate", str(out), "--backend", "onnx"]) == 0
    assert "closed loop at the reproduction's scale: 1 tracks" in capsys.readouterr().out
    onnx = json.loads((out / "eval" / "results.json").read_text())
    assert onnx["config"]["backend"] == "onnx" and results["config"]["backend"] == "torch"
    sizes = ("closed_loop_tracks", "driving_tracks", "closed_loop_steps")
    assert [onnx["config"][k] for k in sizes] == [results["config"][k] for k in sizes] == [1, 1, 40]
    for name, entry in results["closed_loop"]["drivers"].items():
        for mine, theirs in zip(
            entry["per_seed"], onnx["closed_loop"]["drivers"][name]["per_seed"], strict=True
        ):
            assert theirs["lap_fraction"] == mine["lap_fraction"], name
            assert theirs["reward"] == pytest.approx(mine["reward"], abs=1e-3), name
    assert list((out / "runs" / "seed_0" / "model2" / "backend").glob("*-onnx.onnx"))
    # Every scale records through the hood camera, and closed loop drove through it too.
    assert results["closed_loop"]["camera"] == "hood"
    assert json.loads((out / "data" / "meta" / "info.json").read_text())["camera"] == "hood"

    # Watching a trained Model2 drive: the GIF shows the hood view (sky on top) and its map.
    gif = tmp_path / "model2.gif"
    run = out / "runs" / "seed_0" / "model2"
    assert main(["drive", "--model", str(run), "--max-steps", "20", "--video", str(gif)]) == 0
    assert "track 900000" in capsys.readouterr().out
    with Image.open(gif) as image:
        assert image.n_frames == 10  # every second of 20 steps
        first = np.asarray(image.convert("RGB"))
    assert first.shape == (96 * 3, (96 * 2 + 2) * 3, 3)
    sky = first[:20, : 96 * 3].reshape(-1, 3).astype(int).mean(0)
    assert sky[2] > sky[0] + 40  # blue above the horizon: a hood frame, not top-down grass

    # The driving section's driver was given the speed: drive --model says so and shows it.
    # --video-every 5: every fifth of the 20 steps, at 10 fps (real time).
    run = out / "runs" / "seed_0" / "model1_dagger"
    argv = ["drive", "--model", str(run), "--max-steps", "20", "--video", str(gif)]
    assert main([*argv, "--video-every", "5"]) == 0
    assert "speed given to the driver: mean" in capsys.readouterr().out
    with Image.open(gif) as image:
        assert image.n_frames == 4 and image.info["duration"] == 100
        shown = np.asarray(image.convert("RGB"))
    assert shown.shape == (96 * 3 + 18, (96 * 2 + 2) * 3, 3)  # + the speed strip below


def test_reproduce_refuses_a_folder_that_is_not_a_reproduction(tmp_path, capsys):
    run = tmp_path / "a_training_run"  # e.g. a copy of a run folder
    run.mkdir()
    (run / "config.json").write_text("{}")
    assert main(["reproduce", "--scale", "test", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert f"{run}: exists and is not a reproduction (no reproduce.json); choose another" in err
    assert [p.name for p in run.iterdir()] == ["config.json"]  # nothing added
    (tmp_path / "a_file").write_text("")
    assert main(["reproduce", "--scale", "test", "--out", str(tmp_path / "a_file")]) == 2
    assert "a_file: exists and is not a folder" in capsys.readouterr().err
    # A new or empty folder starts a reproduction; one with reproduce.json resumes.
    from gazedrive.reproduce.pipeline import check_reproduction_folder

    check_reproduction_folder(tmp_path / "new")
    (tmp_path / "empty").mkdir()
    check_reproduction_folder(tmp_path / "empty")
    (run / "reproduce.json").write_text("{}")
    check_reproduction_folder(run)
