"""The perfect-gaze upper bound (issue 15): a driver trained on the dataset's true gaze maps
drives with the synthetic driver's map of the true state, through the Gymnasium env's gaze."""

from __future__ import annotations

import shutil
from dataclasses import asdict

import gymnasium as gym
import numpy as np
import onnxruntime as ort
import pytest
import torch

from gazedrive.cli import main
from gazedrive.data.datasets import load_gaze_maps
from gazedrive.data.reader import DatasetReader
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.eval.offline import evaluate_run, predict_episodes
from gazedrive.eval.perfect_gaze import episode_maps
from gazedrive.gaze.maps.saliency import SaliencyConfig, salmaps_dataset
from gazedrive.gaze.sync.dataset import SyncConfig, sync_dataset
from gazedrive.gaze.synth.episodes import SynthGazeConfig, synth_dataset
from gazedrive.models.export import export_onnx
from gazedrive.models.pipeline import Pipeline, RunPolicy
from gazedrive.models.run_info import RunInfo
from gazedrive.sim.lockstep import DriveSpec, run_groups
from gazedrive.train.config import resolve_config
from gazedrive.train.loop import fit
from gazedrive.train.policy import PerfectGazePolicy, policy_for, true_maps
from gazedrive.train.tasks import driver_input, make_task


@pytest.fixture(scope="module")
def gaze_data(tiny_dataset, tmp_path_factory):
    """The tiny dataset with its gaze made as reproduce makes it: synthetic, synced, salmaps."""
    root = tmp_path_factory.mktemp("pg") / "ds"
    shutil.copytree(tiny_dataset.root, root)
    synth_dataset(root, SynthGazeConfig(), overwrite=True, progress=False)
    sync_dataset(root, SyncConfig(), progress=False)
    salmaps_dataset(root, SaliencyConfig(), progress=False)
    return root


@pytest.fixture(scope="module", params=["multiply", "two-stream"])
def gaze_run(request, gaze_data, tmp_path_factory):
    config = resolve_config(
        "driver",
        str(gaze_data),
        epochs=1,
        batch_size=64,
        input="gaze",
        fusion=request.param,
        speed_input=True,
    )
    run = tmp_path_factory.mktemp(f"pg_{request.param}") / "run"
    fit(config, run, progress=False)
    return run, config


def test_true_maps_are_eq1_at_the_point_and_zero_without_gaze():
    sigma = 20 / 227 * 96
    maps = true_maps(np.array([[40.5, 30.5], [np.nan, np.nan]]), 96, 96, sigma)
    assert maps.shape == (2, 96, 96) and maps.dtype == np.float32
    assert maps[0, 30, 40] == pytest.approx(1.0, abs=1e-3)  # the pixel centre under the gaze
    # one σ to the right: exp(−1/2), to float16's precision
    col = 40 + round(sigma)
    expected = np.exp(-((col + 0.5 - 40.5) ** 2) / (2 * sigma**2))
    assert maps[0, 30, col] == pytest.approx(expected, abs=2e-3)
    assert not maps[1].any()


def test_true_maps_of_the_recorded_points_are_the_maps_training_loads(gaze_data):
    # The closed loop recomputes maps from points; from the recorded points it must give
    # exactly what training loaded from salmaps.
    reader = DatasetReader(gaze_data)
    salmaps = SalmapsReader(gaze_data)
    ep = salmaps.load(
        0, frame_shape=tuple(reader.frame_shape[:2]), length=len(reader.load_table(0))
    )
    sigma = SaliencyConfig().sigma(reader.frame_shape[1])
    from_points = true_maps(ep.gaze, *reader.frame_shape[:2], sigma)
    loaded = load_gaze_maps(reader, salmaps, [0]).float().numpy()
    np.testing.assert_array_equal(from_points, loaded)
    assert ep.valid.mean() > 0.5


def test_a_gaze_driver_sees_in_training_what_its_pipeline_computes(gaze_run, gaze_data, tmp_path):
    run, config = gaze_run
    pipeline = Pipeline.from_run(run)
    assert pipeline.kind == "gaze" and pipeline.takes_gaze and pipeline.attention is None
    info = RunInfo.read(run)
    reader = DatasetReader(gaze_data)
    frames = reader.load_frames(1)[::10].copy()
    maps = episode_maps(info, reader, 1)[::10]
    task = make_task(config)
    batch = {"frames": torch.from_numpy(frames.copy()), "gaze": torch.from_numpy(maps)}
    batch["frames"][:, -reader.dataset_info.hud_rows :] = 0  # the loader zeroes the HUD rows
    with torch.no_grad():
        trained_on = driver_input(batch, "gaze", task.floor, config.fusion)
        seen = pipeline.model_input(torch.from_numpy(frames), torch.from_numpy(maps))
    torch.testing.assert_close(trained_on, seen, atol=1e-6, rtol=0)
    # The map matters: with no gaze the multiplied input is black.
    assert (trained_on[:, :3].abs().sum() > 0) and not driver_input(
        {**batch, "gaze": torch.zeros_like(batch["gaze"])}, "gaze", 0.0, "multiply"
    ).any()

    speed = np.linspace(0, 60, len(frames)).astype(np.float32)
    export_onnx(pipeline, tmp_path / "g.onnx")
    session = ort.InferenceSession(str(tmp_path / "g.onnx"), providers=["CPUExecutionProvider"])
    got = session.run(None, {"frames": frames, "speed": speed, "gaze_maps": maps})[0]
    assert np.abs(got - pipeline.act(frames, speed, maps)).max() <= 1e-4
    with pytest.raises(ValueError, match="maps="):
        pipeline.act(frames, speed)


def test_offline_eval_feeds_the_dataset_maps(gaze_run, gaze_data):
    run, _ = gaze_run
    reader = DatasetReader(gaze_data)
    row = evaluate_run(run, reader, [4])
    pipeline, info = Pipeline.from_run(run), RunInfo.read(run)
    predicted, target = predict_episodes(
        pipeline, reader, [4], maps_of=lambda i: episode_maps(info, reader, i)
    )
    assert row["mean"] == pytest.approx(float(((predicted - target) ** 2).mean()))
    # Blank maps give other actions: the offline number does depend on the maps fed.
    blank, _ = predict_episodes(
        pipeline, reader, [4], maps_of=lambda i: np.zeros_like(episode_maps(info, reader, i))
    )
    assert np.abs(blank - predicted).max() > 1e-4


def test_closed_loop_drives_with_the_true_state_map_of_the_gym_env(gaze_run, gaze_data):
    run, _ = gaze_run
    factory = policy_for(run)
    assert isinstance(factory, PerfectGazePolicy) and factory.takes_gaze
    with pytest.raises(GazedriveError, match="PerfectGazePolicy"):
        RunPolicy(run)
    seed, steps = 900_000, 30
    [result] = run_groups([DriveSpec(seed=seed, max_steps=steps)], factory, progress=False)

    # The same drive by hand: the registered env with the dataset's synthetic gaze model,
    # eq. 1 around its info["gaze"], the pipeline on frame, speed and map.
    pipeline = Pipeline.from_run(run)
    sigma = SaliencyConfig().sigma(96)
    env = gym.make(
        "gazedrive/CarRacingTop-v0",
        synthetic_gaze=True,
        gaze_config={k: v for k, v in asdict(SynthGazeConfig()).items()},
        max_episode_steps=steps,
    )
    obs, info = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        maps = true_maps(info["gaze"][None], 96, 96, sigma)
        action = pipeline.act(obs["frame"][None], obs["speed"], maps)[0]
        obs, reward, terminated, truncated, info = env.step(action)
        total, done = total + reward, terminated or truncated
    env.close()
    assert result["steps"] == steps
    assert result["reward"] == pytest.approx(total, abs=1e-6)


def test_the_bound_needs_synthetic_gaze(gaze_run, tmp_path):
    run, _ = gaze_run
    info = RunInfo.read(run)
    data = tmp_path / "ds"
    shutil.copytree(info.data, data, ignore=shutil.ignore_patterns("frames"))
    (data / "gaze" / "config.json").write_text('{"config": "OgamaImport"}')
    moved = tmp_path / "run"
    shutil.copytree(run, moved)
    config = (moved / "config.json").read_text().replace(info.data, str(data))
    (moved / "config.json").write_text(config)
    with pytest.raises(GazedriveError, match="SynthGazeConfig"):
        PerfectGazePolicy(moved)


def test_drive_model_refuses_a_perfect_gaze_driver(gaze_run, capsys):
    # Its map comes from the synthetic-gaze env of closed-loop evaluation; the watched
    # one-track drive has none (the chooser says so before any backend is timed).
    run, _ = gaze_run
    assert main(["drive", "--model", str(run), "--max-steps", "5"]) == 2
    assert "cannot be watched" in capsys.readouterr().err
    assert not (run / "backend.json").exists()
