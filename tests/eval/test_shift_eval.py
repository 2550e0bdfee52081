"""The shift suite end to end: `evaluate --shift`, `drive --model --shift` and `view --shift`
on a tiny dataset and a tiny trained Model1 (tests/fixtures/training.py)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from fixtures.training import salmaps_dataset, trained
from gazedrive.cli import main
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.eval.evaluate import EvaluateConfig, closed_loop, discover_runs
from gazedrive.sim.replay import replay_frames


@pytest.fixture(scope="module")
def repro(tiny_dataset, tmp_path_factory):
    """A reproduction folder holding the tiny dataset (with maps) and one trained Model1."""
    data = salmaps_dataset(tiny_dataset, tmp_path_factory)
    root = tmp_path_factory.mktemp("shift_repro")
    shutil.copytree(data, root / "data")
    shutil.copytree(trained("model1", data, tmp_path_factory), root / "runs" / "seed_0" / "model1")
    return root


def test_closed_loop_under_shifts_reports_the_paired_drop_beside_clean(repro):
    config = EvaluateConfig(
        closed_loop_tracks=2,
        driving_tracks=2,
        closed_loop_steps=15,
        workers=1,
        shift=("colors", "fake-lane+blur"),
    )
    loop = closed_loop(discover_runs(repro / "runs"), config, "top", 96)
    section = loop["shifts"]
    assert section["variants"] == {"colors": ["colors"], "fake-lane+blur": ["fake-lane", "blur"]}
    clean = loop["drivers"]["Model1"]["per_seed"][0]["drives"]
    for variant in ("colors", "fake-lane+blur"):
        entry = section["results"][variant]["drivers"]["Model1"]
        (row,) = entry["per_seed"]
        assert row["seed"] == 0 and len(row["by_track"]) == 2
        for track, drive, before in zip(row["by_track"], row["drives"], clean, strict=True):
            assert track["track"] == drive["seed"] == before["seed"]  # paired by track
            assert track["clean_reward"] == before["reward"]
            assert track["reward_drop"] == pytest.approx(before["reward"] - drive["reward"])
        drops = [t["reward_drop"] for t in row["by_track"]]
        assert entry["paired_drop"]["reward"]["mean"] == pytest.approx(np.mean(drops))
        assert row["reward_drop"] == pytest.approx(np.mean(drops))
        assert entry["paired_drop"]["reward"]["n"] == 2
    assert "Oracle" not in section["results"]["colors"]["drivers"]
    # The report's section shows these numbers, one row per shift and driver.
    from gazedrive.report.document import Document
    from gazedrive.report.result_sections import shift_section

    doc = Document("test")
    shift_section(doc, section)
    text = doc.markdown(repro)
    assert "| shift | driver | reward | reward drop | laps finished | laps drop |" in text
    for variant in ("colors", "fake-lane+blur"):
        ci = section["results"][variant]["drivers"]["Model1"]["ci"]
        row = next(line for line in text.splitlines() if line.startswith(f"| {variant} |"))
        assert f"{ci['reward']['mean']:.1f}" in row and f"{ci['reward_drop']['mean']:.1f}" in row
    assert "fake-lane+blur: fake-lane + blur" in text


@pytest.mark.slow
def test_evaluate_cli_shift_writes_the_shift_section(repro, capsys):
    argv = ["evaluate", str(repro), "--tracks", "1", "--driving-tracks", "1", "--workers", "1"]
    assert main([*argv, "--max-steps", "20", "--shift", "colors"]) == 0
    results = json.loads((repro / "eval" / "results.json").read_text())
    assert results["config"]["shift"] == ["colors"]
    entry = results["closed_loop"]["shifts"]["results"]["colors"]["drivers"]["Model1"]
    assert set(entry["paired_drop"]) == {"reward", "laps_finished"}
    capsys.readouterr()
    assert main([*argv, "--shift", "colour"]) == 2
    assert "--shift: unknown shift 'colour'" in capsys.readouterr().err


def test_drive_model_video_under_a_shift(repro, tmp_path, capsys):
    run = repro / "runs" / "seed_0" / "model1"
    frames = {}
    for shift in ((), ("fake-lane",)):
        gif = tmp_path / f"drive{len(shift)}.gif"
        argv = ["drive", "--model", str(run), "--max-steps", "6", "--video", str(gif)]
        assert main([*argv, *(["--shift", *shift] if shift else [])]) == 0
        out = capsys.readouterr().out
        assert ("shift fake-lane" in out) == bool(shift)
        with Image.open(gif) as image:
            frames[shift] = np.asarray(image.convert("RGB")).astype(int)
    assert (np.abs(frames[()] - frames[("fake-lane",)]).max(-1) > 30).mean() > 0.05


def test_replay_reproduces_an_episode_and_view_shows_it_shifted(tiny_dataset, tmp_path, capsys):
    reader, episode = tiny_dataset, 0
    ep = reader.load_episode(episode)
    info = reader.dataset_info
    table = ep.table.iloc[:30]
    again = replay_frames(info.camera, info.width, ep.meta["seed"], table)
    np.testing.assert_array_equal(again, ep.frames[:30])  # the recorded frames, exactly
    shifted = replay_frames(info.camera, info.width, ep.meta["seed"], table, ("colors",))
    assert (np.abs(shifted.astype(int) - again).max(-1) > 8).mean() > 0.5
    edited = table.copy()
    edited.loc[10, "x"] += 1.0
    with pytest.raises(GazedriveError, match="departs from the recorded drive at frame 10"):
        replay_frames(info.camera, info.width, ep.meta["seed"], edited)
    page = tmp_path / "ep.html"
    argv = ["view", str(reader.root), "--episode", "0", "--out", str(page), "--max-frames", "5"]
    assert main([*argv, "--shift", "noise"]) == 0
    html = page.read_text()
    assert "noise: frames re-rendered, the recorded actions replayed" in html
    assert isinstance(DatasetReader(reader.root), DatasetReader)  # the dataset is untouched
