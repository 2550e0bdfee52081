"""Saliency evaluation on frames that are not 96×96: a 64-px hood dataset, untrained models.

The models' input is always 96×96 (RoadSal's FC layer is sized for it); evaluation must give
them the frames the way training and the Pipeline do, and score the maps at 64×64.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fixtures.datasets import make_dataset
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.eval import saliency_eval
from gazedrive.eval.evaluate import EvaluateConfig, saliency
from gazedrive.eval.salmetrics import METRICS
from gazedrive.gaze.maps.saliency import SaliencyConfig, salmaps_dataset
from gazedrive.gaze.sync.dataset import SyncConfig, sync_dataset
from gazedrive.gaze.synth.episodes import SynthGazeConfig, synth_dataset
from gazedrive.models.io import WEIGHTS_FILE, build_model, save_model

SIDE = 64


@pytest.fixture(scope="module")
def hood64(tmp_path_factory):
    """collect --camera hood --frame-size 64 --episodes 2 --max-steps 30, gaze synth, sync,
    salmaps; and untrained RoadSal and Net1 runs."""
    base = tmp_path_factory.mktemp("hood64")
    reader = make_dataset(base / "ds", episodes=2, max_steps=30, camera="hood", frame_size=SIDE)
    synth_dataset(reader.root, SynthGazeConfig(), progress=False)
    sync = SyncConfig()
    sync_dataset(reader.root, sync, progress=False)
    salmaps_dataset(reader.root, SaliencyConfig(sync_hash=sync.config_hash()), progress=False)
    runs = {}
    torch.manual_seed(0)
    for kind, folder in (("roadsal", "roadsal"), ("net1", "net1")):
        (base / folder).mkdir()
        save_model(base / folder / WEIGHTS_FILE, build_model(kind))
        runs[folder] = base / folder
    return reader, SalmapsReader(reader.root), runs


def test_attention_maps_of_64px_frames_come_back_at_64px(hood64):
    reader, salmaps, runs = hood64
    frames, maps, fix = saliency_eval.ground_truth(reader, salmaps, reader.episode_indices())
    assert frames.shape[1:] == (SIDE, SIDE, 3) and maps.shape[1:] == (SIDE, SIDE)
    hud = reader.dataset_info.hud_rows
    for folder in ("roadsal", "net1"):
        pred = saliency_eval.attention_maps(runs[folder], frames, hud, batch_size=16)
        assert pred.shape == (len(frames), SIDE, SIDE) and pred.dtype == np.float32
        assert np.isfinite(pred).all() and pred.min() >= 0.0 and pred.max() <= 1.0
        scores = saliency_eval.score_maps(pred, maps, fix)
        assert set(scores) == set(METRICS) and all(np.isfinite(v) for v in scores.values())


@pytest.mark.parametrize("stride", [1, 4, 7])
def test_a_stride_picked_while_reading_keeps_the_frames_a_stride_of_all_keeps(hood64, stride):
    """Evaluation keeps every stride-th frame with gaze episode by episode (a large test set
    is never held whole): the same frames, maps and fixations as striding the whole set."""
    reader, salmaps, _ = hood64
    episodes = reader.episode_indices()
    whole = saliency_eval.ground_truth(reader, salmaps, episodes)
    picked = saliency_eval.ground_truth(reader, salmaps, episodes, stride)
    assert len(picked[0]) == len(range(0, len(whole[0]), stride))
    for a, b in zip(whole, picked, strict=True):
        np.testing.assert_array_equal(a[::stride], b)


def test_evaluate_saliency_runs_on_a_64px_hood_dataset(hood64):
    reader, salmaps, runs = hood64
    episodes = reader.episode_indices()
    results, samples = saliency(
        reader, salmaps, {0: runs}, episodes[-1:], episodes[:-1], EvaluateConfig(samples=2)
    )
    for name in ("RoadSal", "Net1"):
        row = results["models"][name]["per_seed"][0]
        assert all(np.isfinite(row[m]) for m in METRICS)
    assert samples["roadsal"].shape[1:] == (SIDE, SIDE)
    assert set(results["baselines"]) == {"uniform", "centre prior", "mean training map"}
