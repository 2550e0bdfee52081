"""DAgger with the oracle on the real simulator: labels, aggregation, retraining, kill-resume;
and drivers given the speed (training, pipeline, ONNX)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from fixtures.training import REPO
from gazedrive import constants
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.models.export import export_onnx
from gazedrive.models.pipeline import Pipeline
from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.oracle import PurePursuitOracle
from gazedrive.train.config import resolve_config
from gazedrive.train.dagger import DaggerConfig, dagger, dagger_episodes
from gazedrive.train.dagger_config import PICK_TOLERANCE
from gazedrive.train.loop import fit

TINY = {"rounds": 1, "drives_per_round": 2, "max_steps": 40, "epochs_per_round": 1}


@pytest.fixture(scope="module")
def speed_driver(tiny_dataset, tmp_path_factory):
    """A Model1 given the speed, trained one epoch on the tiny dataset (round 0)."""
    run = tmp_path_factory.mktemp("speed") / "model1s"
    config = resolve_config(
        "driver", str(tiny_dataset.root), epochs=1, batch_size=32, speed_input=True
    )
    fit(config, run, progress=False)
    return run


def test_speed_driver_pipeline_and_onnx_take_the_speed(speed_driver, tiny_dataset, tmp_path):
    pipeline = Pipeline.from_run(speed_driver)
    assert pipeline.takes_speed
    frames = tiny_dataset.load_frames(4)[::15].copy()
    slow = pipeline.act(frames, np.zeros(len(frames)))
    fast = pipeline.act(frames, np.full(len(frames), 80.0))
    assert not np.allclose(slow, fast)  # the speed reaches the actions
    with pytest.raises(ValueError, match="speed"):
        pipeline.act(frames)
    export_onnx(pipeline, tmp_path / "m.onnx")
    session = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    speed = np.linspace(0, 90, len(frames)).astype(np.float32)
    got = session.run(None, {"frames": frames, "speed": speed})[0]
    assert np.abs(got - pipeline.act(frames, speed)).max() <= 1e-4


def replay_labels(episode) -> np.ndarray:
    """Re-drive the recorded executed actions and ask a fresh oracle at every state."""
    sim = CarRacingSimulator(max_steps=len(episode.table) + 1)
    try:
        sim.reset(episode.meta["seed"])
        oracle = PurePursuitOracle(sim.track())
        executed = episode.table[list(constants.EXECUTED_COLUMNS)].to_numpy(np.float32)
        labels = []
        for action in executed:
            labels.append(oracle.act(sim.car_state()).action)
            sim.step(action)
        return np.stack(labels)
    finally:
        sim.close()


def test_a_dagger_round_appends_oracle_labelled_episodes_that_training_reads(
    speed_driver, tmp_path
):
    out = tmp_path / "dagger"
    state = dagger(speed_driver, out, DaggerConfig(**TINY, curve_tracks=1, workers=1), False)
    reader = DatasetReader(out / "data")
    added = dagger_episodes(reader)
    assert len(added) == 2 and [r["round"] for r in state["rounds"]] == [0, 1]
    rows = reader.episodes.set_index(constants.EPISODE_INDEX).loc[added]
    assert set(rows["split"]) == {"train"} and set(rows["round"]) == {1}
    assert set(rows["beta"]) == {0.5} and set(rows["source"]) == {"dagger"}
    for index in added:
        episode = reader.load_episode(index)
        assert np.allclose(episode.actions, replay_labels(episode), atol=1e-6)
        executed = episode.table[list(constants.EXECUTED_COLUMNS)].to_numpy(np.float32)
        assert not np.allclose(executed, episode.actions)  # the driver had the wheel at times
    # The base episodes are there too (linked), and round 1 trained on all of them.
    base = DatasetReader(json.loads((speed_driver / "config.json").read_text())["data"])
    assert set(base.episode_indices()) < set(reader.episode_indices())
    config = json.loads((out / "rounds" / "round_01" / "config.json").read_text())
    train_frames = int(reader.episodes.query("split == 'train'")["length"].sum())
    assert config["fit_samples"] + config["val_samples"] == train_frames
    assert config["init"].endswith("round_00") and config["speed_input"] is True
    assert config["select"] == "last"  # a round keeps the driver trained on its data
    assert Pipeline.from_run(out).takes_speed  # OUT is the picked round's driver run
    assert state["rounds"][1]["curve"]["tracks"] == 1
    # Where each round's time went, in wall seconds per part.
    assert set(state["rounds"][0]["seconds"]) == {"link", "curve"}
    assert set(state["rounds"][1]["seconds"]) == {"drive", "train", "curve"}
    assert all(v >= 0 for r in state["rounds"] for v in r["seconds"].values())
    assert state["rounds"][1]["seconds"]["train"] > 0
    # OUT holds the round with the best validation reward (ties: the later); --pick last
    # makes it the last round's, without driving or training again.
    rewards = [r["curve"]["reward"] for r in state["rounds"]]
    best = max(i for i, r in enumerate(rewards) if r >= max(rewards) - PICK_TOLERANCE)
    assert state["picked"] == best
    assert (out / "weights.safetensors").read_bytes() == (
        out / "rounds" / f"round_{best:02d}" / "weights.safetensors"
    ).read_bytes()
    last = dagger(speed_driver, out, DaggerConfig(**TINY, curve_tracks=1, pick="last"), False)
    assert last["picked"] == 1 and last["rounds"] == state["rounds"]
    assert (out / "weights.safetensors").read_bytes() == (
        out / "rounds" / "round_01" / "weights.safetensors"
    ).read_bytes()
    state = dagger(speed_driver, out, DaggerConfig(**TINY, curve_tracks=1, workers=1), False)
    # A finished run resumed with another worker count (a speed setting) redoes nothing; a
    # changed setting is refused by name; a folder that is not a DAgger run is never written.
    saved = json.loads((out / "dagger.json").read_text())
    again = dagger(speed_driver, out, DaggerConfig(**TINY, curve_tracks=1, workers=2), False)
    assert again == saved and len(dagger_episodes(DatasetReader(out / "data"))) == 2
    longer = DaggerConfig(**{**TINY, "max_steps": 50}, curve_tracks=1, workers=1)
    with pytest.raises(GazedriveError, match=r"--max-steps 40 → 50; use the original"):
        dagger(speed_driver, out, longer, False)
    before = sorted(p.name for p in speed_driver.parent.iterdir())
    with pytest.raises(GazedriveError, match="is not a DAgger run"):
        dagger(speed_driver, speed_driver.parent, DaggerConfig(**TINY, workers=1), False)
    assert sorted(p.name for p in speed_driver.parent.iterdir()) == before


def test_the_picked_round_is_the_best_on_validation_ties_to_the_later_else_the_last():
    def rounds(*rewards):
        return [{"round": i, "curve": {"reward": r}} for i, r in enumerate(rewards)]

    best, last = DaggerConfig(pick="best"), DaggerConfig(pick="last")
    # One seed of the after-DAgger study: its last round had undone the one before.
    assert best.picked_round(rounds(513.1, 379.6, 928.7, 541.2)) == 2
    assert last.picked_round(rounds(513.1, 379.6, 928.7, 541.2)) == 3
    assert best.picked_round(rounds(306.5, 668.7, 928.1, 935.7)) == 3
    assert best.picked_round(rounds(900.0, 930.0, 930.0)) == 2  # a tie: the later round
    # Within PICK_TOLERANCE (50) of the best counts as tied: a lap a few seconds slower.
    assert best.picked_round(rounds(221.4, 444.2, 933.7, 930.7)) == 3
    assert best.picked_round(rounds(221.4, 933.7, 883.8)) == 2
    assert best.picked_round(rounds(221.4, 933.7, 883.6)) == 1
    no_curve = [{"round": 0, "curve": None}, {"round": 1, "curve": None}]
    assert best.picked_round(no_curve) == 1
    with pytest.raises(ValueError, match="pick"):
        DaggerConfig(pick="first")


@pytest.mark.slow  # long end-to-end work (the default suite's 10 minutes)
def test_dagger_killed_mid_round_keeps_every_completed_round(speed_driver, tmp_path):
    out = tmp_path / "dagger"
    command = [
        sys.executable, "-m", "gazedrive.cli", "dagger", str(speed_driver), "--out", str(out),
        "--rounds", "2", "--drives-per-round", "1", "--max-steps", "30",
        "--epochs-per-round", "1", "--curve-tracks", "0", "--workers", "1", "--no-progress",
    ]  # fmt: skip
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    proc = subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.DEVNULL)
    state_file, deadline = out / "dagger.json", time.time() + 240
    while time.time() < deadline:  # kill once round 1 is committed and round 2 has begun
        if state_file.is_file() and len(json.loads(state_file.read_text())["rounds"]) == 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed = json.loads(state_file.read_text())
    assert len(killed["rounds"]) == 2  # rounds 0 and 1 committed, round 2 not
    done = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    final = json.loads(state_file.read_text())
    assert final["rounds"][:2] == killed["rounds"]
    assert [r["round"] for r in final["rounds"]] == [0, 1, 2]
    assert len(dagger_episodes(DatasetReader(out / "data"))) == 2


def test_dagger_resumes_a_round_killed_before_its_first_checkpoint(speed_driver, tmp_path):
    # What a kill leaves between a round's config.json and its first checkpoint: the round's
    # folder holds a config (and the weights it started from), dagger.json lacks its row.
    out = tmp_path / "dagger"
    config = DaggerConfig(**TINY, curve_tracks=0, workers=1)
    finished = dagger(speed_driver, out, config, False)
    state = json.loads((out / "dagger.json").read_text())
    state["rounds"] = state["rounds"][:1]
    (out / "dagger.json").write_text(json.dumps(state))
    round_1 = out / "rounds" / "round_01"
    shutil.rmtree(round_1 / "checkpoint")
    (round_1 / "metrics.jsonl").unlink()
    assert (round_1 / "config.json").is_file()
    resumed = dagger(speed_driver, out, config, False)  # was: "already holds a training run"
    assert [r["round"] for r in resumed["rounds"]] == [0, 1]
    assert resumed["rounds"][1]["episodes"] == finished["rounds"][1]["episodes"]
    assert (round_1 / "checkpoint").is_dir() and len(
        dagger_episodes(DatasetReader(out / "data"))
    ) == 2


def copy_run(run: Path, dest: Path, **changes: object) -> dict:
    """A copy of ``run`` whose config.json has ``changes``; returns the original config."""
    shutil.copytree(run, dest)
    config = json.loads((dest / "config.json").read_text())
    (dest / "config.json").write_text(json.dumps({**config, **changes}))
    return config


def test_dagger_refuses_a_base_run_whose_dataset_is_not_there(speed_driver, tmp_path):
    base = tmp_path / "moved"
    copy_run(speed_driver, base, data="runs/old/data")
    with pytest.raises(GazedriveError, match=r"field 'data' is 'runs/old/data'"):
        dagger(base, tmp_path / "out", DaggerConfig(**TINY, workers=1), False)
    assert not (tmp_path / "out").exists()  # nothing half-made


def test_dagger_resumes_only_from_its_own_base_run(speed_driver, tmp_path, monkeypatch):
    import shutil

    config = DaggerConfig(rounds=1, drives_per_round=1, max_steps=20, curve_tracks=0, workers=1)
    out = tmp_path / "dagger"
    saved = dagger(speed_driver, out, config, False)
    state_file = out / "dagger.json"
    # Another driver run (a copy: same task, same dataset) does not continue this folder.
    other = tmp_path / "other"
    shutil.copytree(speed_driver, other)
    named = f"base run {speed_driver}, not of {other}; resume it from"
    with pytest.raises(GazedriveError, match=re.escape(named)):
        dagger(other, out, config, False)
    assert json.loads(state_file.read_text()) == saved  # nothing trained on
    # Another spelling of the same folder resumes (and redoes nothing), and so does a
    # dagger.json holding a relative name, as older ones may, given from the folder it names.
    os.symlink(speed_driver, tmp_path / "link")
    assert dagger(tmp_path / "link", out, config, False) == saved
    state_file.write_text(json.dumps({**saved, "base_run": speed_driver.name}))
    monkeypatch.chdir(speed_driver.parent)
    assert dagger(speed_driver, out, config, False)["rounds"] == saved["rounds"]


def test_dagger_names_the_task_of_a_run_that_is_no_driver(speed_driver, tmp_path):
    base = tmp_path / "roadsal"
    config = copy_run(speed_driver, base, task="roadsal")
    with pytest.raises(GazedriveError, match=r"task is 'roadsal'; DAgger needs .*task 'driver'"):
        dagger(base, tmp_path / "out", DaggerConfig(**TINY, workers=1), False)
    (base / "config.json").write_text(json.dumps(config))
    (base / "weights.safetensors").unlink()
    with pytest.raises(GazedriveError, match=r"no weights\.safetensors; DAgger needs a trained"):
        dagger(base, tmp_path / "out", DaggerConfig(**TINY, workers=1), False)
    assert not (tmp_path / "out").exists()
