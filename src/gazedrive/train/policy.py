"""Which policy drives a trained driver run in closed loop: :func:`policy_for`, the one
chooser of evaluation, the fusion study, DAgger and ``drive --model``.

A run drives through one of three :class:`gazedrive.policy_factory.PolicyFactory` classes:

- :class:`gazedrive.models.pipeline.RunPolicy`: the run's ``Pipeline`` in torch fp32, the
  reference;
- :class:`gazedrive.models.backend.BackendPolicy`: the same driver on an inference backend
  (ONNX Runtime, int8 for watching only), by name or chosen by measurement;
- :class:`PerfectGazePolicy` (here): a driver trained on the true gaze map
  (:mod:`gazedrive.eval.perfect_gaze`'s bound), given the synthetic eye's map of the true
  state each step.

The chooser lives in ``train`` because DAgger, the lowest of its users, does; and so does the
perfect-gaze policy, because it needs the gaze layer's env and maps (``models``, below
``gaze``, may not import them).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import torch

from gazedrive.data.datasets import downsample_maps
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.maps.saliency import SaliencyConfig, gaussian_maps
from gazedrive.gaze.synth.online import make_env
from gazedrive.io import read_json
from gazedrive.models.attention import TRAINING_ONLY_FUSIONS
from gazedrive.models.backend import BackendPolicy, check_exact_backend
from gazedrive.models.pipeline import Pipeline, RunPolicy
from gazedrive.models.run_info import RunInfo
from gazedrive.policy_factory import PolicyFactory

MODEL_SIZE = 96  # the models' input resolution; the maps are resampled to it


def policy_for(
    run: str | Path, backend: str = "torch", purpose: str = "closed_loop"
) -> PolicyFactory:
    """The policy factory a driver run drives with.

    A perfect-gaze driver gets :class:`PerfectGazePolicy` whatever ``backend`` says (its map
    input runs in torch only). Otherwise, for ``purpose`` closed_loop, ``torch`` is
    :class:`RunPolicy`; another named backend is first checked against torch fp32 on the
    run's own frames (:func:`gazedrive.models.backend.check_exact_backend`: evaluation's
    actions must be the fp32 model's; this also builds its ONNX graph here, once, so that the
    workers only load it), then driven by :class:`BackendPolicy`, as is ``auto`` (chosen by
    measurement, never int8). For ``purpose`` interactive (watching a drive), every backend
    is a :class:`BackendPolicy`, int8 allowed.
    """
    if is_perfect_gaze(RunInfo.read(run)):
        return PerfectGazePolicy(run)
    if purpose == "closed_loop":
        if backend == "torch":
            return RunPolicy(run)
        if backend != "auto":
            check_exact_backend(run, backend)
    return BackendPolicy(run, purpose, backend=backend)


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


class PerfectGazePolicy(PolicyFactory):
    """A gaze driver run as a closed-loop policy factory: its drives run in the env with
    synthetic gaze (``make_env``), and each step the policy turns the env's gaze points into
    the true maps and drives with them (``takes_gaze``)."""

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

    def build(self):
        pipeline = Pipeline.from_run(self.run)
        height, width = self.frame_shape

        def act(frames: np.ndarray, speeds: np.ndarray, gaze: np.ndarray) -> np.ndarray:
            return pipeline.act(frames, speeds, true_maps(gaze, height, width, self.sigma))

        return act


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
