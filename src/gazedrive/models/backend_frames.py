"""The frames a driver's inference backends are compared on and int8 is calibrated on:
the run's own test and training episodes (stacked for a frame history, with their speeds),
or seeded random frames for a run without its dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gazedrive.data.frames import history_index
from gazedrive.data.reader import DatasetReader
from gazedrive.models.pipeline import Pipeline
from gazedrive.models.run_info import RunInfo

SAMPLES = 64  # frames compared against torch (and int8 calibration frames)


def sample_frames(
    run: str | Path | None, pipeline: Pipeline, n: int = SAMPLES, calibration: bool = True
):
    """Frames to compare on (the run's test episodes) and to calibrate int8 on (its training
    episodes; None, None without ``calibration``), stacked for a frame history, with their
    speeds; random frames without a dataset. Returns (frames, speeds, calibration,
    calibration speeds, description)."""
    data = RunInfo.read(run).data if run else None
    if data and (Path(data) / "meta").is_dir():
        reader = DatasetReader(data)
        test = reader.episode_indices("test") or reader.episode_indices()
        train = reader.episode_indices("train") or test
        return (
            *episode_frames(reader, test, pipeline, n),
            *(episode_frames(reader, train, pipeline, n) if calibration else (None, None)),
            f"{n} frames of {data} test episodes {test}",
        )
    rng = np.random.default_rng(0)
    shape = (2 * n, *_sample(pipeline))
    frames = rng.integers(0, 256, shape, dtype=np.uint8)
    speeds = rng.uniform(0, 100, 2 * n).astype(np.float32)
    return frames[:n], speeds[:n], frames[n:], speeds[n:], f"{n} random frames"


def _sample(pipeline: Pipeline) -> tuple[int, ...]:
    k, shape = pipeline.history[0], (*pipeline.frame_shape, 3)
    return shape if k == 1 else (k, *shape)


def episode_frames(reader: DatasetReader, episodes: list[int], pipeline: Pipeline, n: int):
    frames = np.concatenate([reader.load_frames(e) for e in episodes])
    tables = [reader.load_table(e) for e in episodes]
    speeds = np.concatenate([t["speed"].to_numpy(np.float32) for t in tables])
    owner = np.concatenate([np.full(len(t), e) for t, e in zip(tables, episodes, strict=True)])
    rows = np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int)
    k, stride = pipeline.history
    if k > 1:
        return frames[history_index(owner, k, stride)[rows]], speeds[rows]
    return frames[rows], speeds[rows]
