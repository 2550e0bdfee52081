"""The perfect-gaze upper bound: a driver given the true gaze map of every frame.

A driver trained with ``--input gaze`` and an input-time fusion (multiply, floor, channel,
two-stream) learns from the dataset's own gaze maps (salmaps: eq. 1 around each frame's
synced gaze point). When it drives, nothing recorded exists, so the map is made the way the
data's was, from the state itself: the synthetic driver of :mod:`gazedrive.gaze.synth.episodes`
(the dataset's ``gaze/config.json``, the same model that made its gaze) looks at the road of
the true pose in the Gymnasium env (``info["gaze"]`` of ``gazedrive/CarRacingHood-v0`` with
``synthetic_gaze=True``), and eq. 1 with the dataset's σ turns the point into the map, area
-resampled to 96×96 as training's maps are. The only difference is the tracker's noise,
which the live eye does not have: the bound is, if anything, generous.

It says whether attention *could* help this driver here, and — against the same fusion with
RoadSal's or SalFCN's map — how much of the gap is the attention model's fault. It needs a
dataset whose gaze is synthetic: a person's gaze cannot be replayed in a new drive.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import torch

from gazedrive.data.datasets import downsample_maps
from gazedrive.data.reader import DatasetReader
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.maps.saliency import SaliencyConfig, gaussian_maps
from gazedrive.gaze.synth.online import make_env
from gazedrive.io import read_json
from gazedrive.models.attention import TRAINING_ONLY_FUSIONS
from gazedrive.models.pipeline import Pipeline, RunPolicy
from gazedrive.models.run_info import RunInfo

MODEL_SIZE = 96  # the models' input resolution; the maps are resampled to it


def is_perfect_gaze(info: RunInfo) -> bool:
    """Whether a driver run drives with the true gaze map (and so needs this policy)."""
    return (
        info.task == "driver" and info.input == "gaze" and info.fusion not in TRAINING_ONLY_FUSIONS
    )


def true_maps(points: np.ndarray, height: int, width: int, sigma: float) -> np.ndarray:
    """Gaze points (N, 2) pixel (col, row), NaN for none → the maps training used for such
    points: eq. 1 at the frame's size, then :func:`as_training_maps`; float32 (N, 96, 96)."""
    points = np.asarray(points, np.float32).reshape(-1, 2)
    valid = np.isfinite(points).all(1)
    return as_training_maps(gaussian_maps(points, height, width, sigma, valid), valid)


def as_training_maps(maps: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Frame-size maps (N, H, W) → what a driver's training batch holds (as
    :func:`gazedrive.data.datasets.load_gaze_maps` loads them): 96×96 area means, zero where
    there is no valid gaze, through float16; float32 (N, 96, 96)."""
    keep = torch.from_numpy(np.asarray(valid, bool))[:, None, None]
    return (downsample_maps(maps, MODEL_SIZE) * keep).to(torch.float16).float().numpy()


class PerfectGazePolicy:
    """A gaze driver run as a picklable closed-loop policy factory (``run_groups``): its drives
    run in the env with synthetic gaze (``make_env``), and each step the policy turns the
    env's gaze points into the true maps and drives with them (``takes_gaze``)."""

    takes_gaze = True

    def __init__(self, run: str | Path) -> None:
        self.run = str(run)
        info = RunInfo.read(run)
        if not is_perfect_gaze(info):
            raise GazedriveError(
                f"{info.source}: not a perfect-gaze driver (input {info.input!r}, fusion "
                f"{info.fusion!r}); drive it with gazedrive.models.pipeline.RunPolicy"
            )
        self.history = info.frame_history
        self.frame_shape = info.frame_shape[:2]
        self.sigma = saliency_config(info).sigma(self.frame_shape[1])
        self.make_env = functools.partial(
            make_env, synthetic_gaze=True, gaze_config=synthetic_gaze_config(Path(info.data))
        )

    def __call__(self):
        import multiprocessing

        if multiprocessing.parent_process() is not None:  # a worker: one thread per process
            torch.set_num_threads(1)
        pipeline = Pipeline.from_run(self.run)
        height, width = self.frame_shape

        def act(frames: np.ndarray, speeds: np.ndarray, gaze: np.ndarray) -> np.ndarray:
            return pipeline.act(frames, speeds, true_maps(gaze, height, width, self.sigma))

        return act


def policy_for(run: str | Path) -> RunPolicy | PerfectGazePolicy:
    """The closed-loop policy factory of a driver run: a perfect-gaze driver's, else the
    pipeline's own."""
    info = RunInfo.read(run)
    return PerfectGazePolicy(run) if is_perfect_gaze(info) else RunPolicy(run)


def synthetic_gaze_config(data: Path) -> dict:
    """The synthetic gaze model's settings that made a dataset's gaze (``gaze/config.json``)."""
    path = data / "gaze" / "config.json"
    if not path.is_file():
        raise GazedriveError(
            f"{path}: missing; the perfect-gaze bound needs the synthetic gaze model that made "
            "the dataset's gaze (`gazedrive gaze synth`)"
        )
    values = read_json(path, "the gaze stage's config")
    if values.get("config") != "SynthGazeConfig":
        raise GazedriveError(
            f"{path}: field 'config' is {values.get('config')!r}; expected 'SynthGazeConfig' "
            "(a recorded person's gaze cannot be replayed in a new drive)"
        )
    return {k: v for k, v in values.items() if k != "config"}


def saliency_config(info: RunInfo) -> SaliencyConfig:
    """The salmaps settings (σ) of the maps a gaze driver was trained on."""
    reader = SalmapsReader(info.data, info.config.get("salmaps"))
    values = read_json(reader.folder / "config.json", "a salmaps config")
    return SaliencyConfig(**{k: v for k, v in values.items() if k != "config"})


def episode_maps(info: RunInfo, reader: DatasetReader, episode: int) -> np.ndarray:
    """The true maps a gaze driver gets offline for an episode's frames: the dataset's own,
    exactly as training loaded them, (N, 96, 96) float32."""
    salmaps = SalmapsReader(reader.root, info.config.get("salmaps"))
    length = len(reader.load_table(episode))
    ep = salmaps.load(episode, frame_shape=tuple(reader.frame_shape[:2]), length=length)
    return as_training_maps(ep.maps, ep.valid)
