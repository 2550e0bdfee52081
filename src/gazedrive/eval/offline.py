"""Offline evaluation: the paper's Table 1 metric (eq. 6) on the held-out test episodes.

Each driver run is evaluated the way section 5.1 describes: the original frames go through
the run's own pipeline (HUD mask → attention → multiplication → driver), and its actions
are compared with the oracle's. MSE is reported per action and as their mean (eq. 6).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import torch

from gazedrive import constants
from gazedrive.data.frames import history_index
from gazedrive.data.reader import DatasetReader
from gazedrive.eval.perfect_gaze import episode_maps
from gazedrive.models.pipeline import Pipeline
from gazedrive.models.run_info import RunInfo

ACTIONS = ("steer", "gas", "brake")


def predict_episodes(
    pipeline: Pipeline,
    reader: DatasetReader,
    episodes: Iterable[int],
    batch_size: int = 64,  # the fastest measured on 2 AVX2 cores (activations stay in cache)
    maps_of: Callable[[int], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(predicted, oracle) actions, each (N, 3), over the frames of ``episodes`` (stacked as
    a drive stacks them for a driver with a frame history). A driver given the true gaze map
    gets ``maps_of(episode)``, the episode's maps (N, 96, 96)."""
    predicted, target = [], []
    k, stride = pipeline.history
    if pipeline.takes_gaze and maps_of is None:
        raise ValueError("this driver takes the true gaze maps: pass maps_of=")
    for index in episodes:
        episode = reader.load_episode(index)
        speed = episode.table[constants.SPEED].to_numpy(np.float32)
        maps = maps_of(index) if pipeline.takes_gaze else None
        rows = history_index(np.zeros(len(episode.frames)), k, stride) if k > 1 else None
        for start in range(0, len(episode.frames), batch_size):
            window = slice(start, start + batch_size)
            frames = episode.frames[window] if rows is None else episode.frames[rows[window]]
            given = None if maps is None else maps[window]
            predicted.append(pipeline.act(frames, speed[window], given))
        target.append(episode.actions)
    return np.concatenate(predicted), np.concatenate(target)


def mse_table(predicted: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """Eq. 6: squared error per action, averaged over frames, and the mean of the three."""
    per_action = ((predicted - target) ** 2).mean(axis=0)
    row = {name: float(v) for name, v in zip(ACTIONS, per_action, strict=True)}
    row["mean"] = float(per_action.mean())
    return row


def evaluate_run(
    run: str | Path, reader: DatasetReader, episodes: Iterable[int]
) -> dict[str, float]:
    """Table 1 row of one driver run on the given (test) episodes (a perfect-gaze driver with
    the dataset's own gaze maps of them)."""
    # channels_last weights: the frames arrive so (a permuted NHWC view); 1.2x faster here.
    pipeline = Pipeline.from_run(run).to(memory_format=torch.channels_last)
    info = RunInfo.read(run)
    episodes = list(episodes)
    predicted, target = predict_episodes(
        pipeline, reader, episodes, maps_of=lambda i: episode_maps(info, reader, i)
    )
    row = {**mse_table(predicted, target), "frames": len(target)}
    oracle = oracle_actions(reader, episodes)
    if oracle is not None:
        row.update({f"oracle_{k}": v for k, v in mse_table(predicted, oracle).items()})
    return row


def oracle_actions(reader: DatasetReader, episodes: list[int]) -> np.ndarray | None:
    """The oracle's action for each frame's state, (N, 3), where every episode recorded it
    beside a person's action (``drive --human``); None otherwise. With a person's labels,
    Table 1 measures imitation of that person; this second target says how far the models
    are from the expert the simulator can give for the same states."""
    columns = list(constants.ORACLE_ACTION_COLUMNS)
    tables = [reader.load_table(i) for i in episodes]
    if not tables or not all(set(columns) <= set(t.columns) for t in tables):
        return None
    return np.concatenate([t[columns].to_numpy(np.float32) for t in tables])
