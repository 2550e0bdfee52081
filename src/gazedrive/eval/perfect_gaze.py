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

The closed-loop policy is :class:`gazedrive.train.policy.PerfectGazePolicy`, beside the one
chooser of closed-loop policies (low enough for DAgger to use it too); this module keeps what
the offline evaluation feeds such a driver.
"""

from __future__ import annotations

import numpy as np

from gazedrive.data.reader import DatasetReader
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.models.run_info import RunInfo
from gazedrive.train.policy import as_training_maps


def episode_maps(info: RunInfo, reader: DatasetReader, episode: int) -> np.ndarray:
    """The true maps a gaze driver gets offline for an episode's frames: the dataset's own,
    exactly as training loaded them, (N, 96, 96) float32."""
    salmaps = SalmapsReader(reader.root, info.config.get("salmaps"))
    length = len(reader.load_table(episode))
    ep = salmaps.load(episode, frame_shape=tuple(reader.frame_shape[:2]), length=length)
    return as_training_maps(ep.maps, ep.valid)
