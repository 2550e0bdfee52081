"""Saliency metrics of RoadSal, Net1 (and SalFCN, where trained) against the synced gaze,
beside simple baselines.

Ground truth per frame: the eq. 1 map made from the synced gaze point (the continuous map
for CC, KLD and SIM) and the gaze pixel itself (the fixation for NSS and AUC-Judd). Frames
without valid gaze are left out. The models see the frames as training and the Pipeline
give them (HUD masked, resized to 96×96), whatever the dataset's frame size; predictions are
compared at the frame's resolution: RoadSal's 48×48 map is normalised and upsampled as
Model2 uses it, Net1's logits are upsampled and squashed as Model3 uses them, both to H×W.
Baselines: a uniform map (no information), a centre prior (an isotropic Gaussian at the
frame centre, σ = W/4) and the mean ground-truth map of the training frames (the dataset's
own central bias).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from gazedrive.data.frames import frames_to_input, model_frames
from gazedrive.data.reader import DatasetReader
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.eval.salmetrics import METRICS, all_metrics
from gazedrive.models.attention import attention_map, low_res_attention
from gazedrive.models.autotasksal import Net1
from gazedrive.models.io import WEIGHTS_FILE, load_model
from gazedrive.models.roadsal import RoadSal
from gazedrive.models.salfcn import SalFCN


def attention_maps(
    run: str | Path, frames: np.ndarray, hud_rows: int, batch_size: int = 256
) -> np.ndarray:
    """(N, H, W) attention in [0, 1] of a RoadSal or Net1 run for uint8 frames (N, H, W, 3).

    The model sees what training and the Pipeline give it (HUD rows zeroed, resized to
    96×96, ÷255: :func:`gazedrive.data.frames.model_frames`); its map is then brought to the
    frame's own H×W, where the ground truth lives, the way the drivers use it
    (:func:`gazedrive.models.attention.attention_map`).
    """
    path = Path(run) / WEIGHTS_FILE
    model = load_model(path).eval()
    if not isinstance(model, RoadSal | Net1 | SalFCN):
        raise GazedriveError(
            f"{path}: holds a {type(model).__name__}, expected RoadSal, Net1 or SalFCN"
        )
    kind = "roadsal" if isinstance(model, RoadSal) else "autotasksal"
    size = tuple(frames.shape[1:3])
    out = []
    with torch.inference_mode():
        for start in range(0, len(frames), batch_size):
            x = frames_to_input(model_frames(frames[start : start + batch_size], hud_rows))
            if isinstance(model, SalFCN):  # its density, peak 1, upsampled like RoadSal's
                out.append(salfcn_map(model, x, size).numpy())
                continue
            low = low_res_attention(kind, model, x)
            out.append(attention_map(kind, low, size)[:, 0].float().numpy())
    if not out:
        return np.zeros((0, *size), dtype=np.float32)
    return np.concatenate(out)


def salfcn_map(model: SalFCN, x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """SalFCN's 48×48 density ÷ its per-frame max, bilinearly upsampled to ``size``."""
    d = model.density(x).unsqueeze(1)
    d = d / d.amax(dim=(2, 3), keepdim=True).clamp_min(1e-12)
    return torch.nn.functional.interpolate(d, size=size, mode="bilinear", align_corners=False)[:, 0]


def centre_prior(height: int, width: int) -> np.ndarray:
    rows, cols = np.mgrid[0:height, 0:width] + 0.5
    sigma = width / 4
    return np.exp(-((rows - height / 2) ** 2 + (cols - width / 2) ** 2) / (2 * sigma**2))


def ground_truth(
    reader: DatasetReader, salmaps: SalmapsReader, episodes: Iterable[int], stride: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frames, maps, fixations (row, col)) of every ``stride``-th frame with valid gaze,
    counted across the episodes in order; kept episode by episode as they are read, so
    only the kept frames are ever held together, whatever the test set's size."""
    frames, maps, fixations = [], [], []
    seen = 0  # valid frames before this episode
    for index in episodes:
        sal = salmaps.load(index)
        valid = np.flatnonzero(np.asarray(sal.valid, dtype=bool))
        keep = valid[(-seen) % stride :: stride]
        seen += len(valid)
        if not len(keep):
            continue
        frames.append(reader.load_frames(index)[keep])
        maps.append(sal.maps[keep].astype(np.float32))
        gaze = sal.gaze[keep]
        h, w = sal.maps.shape[1:]
        rows = np.clip(np.floor(gaze[:, 1]), 0, h - 1).astype(int)
        cols = np.clip(np.floor(gaze[:, 0]), 0, w - 1).astype(int)
        fixations.append(np.stack([rows, cols], 1))
    if not frames:
        raise ValueError("no frame with valid gaze in the evaluated episodes")
    return np.concatenate(frames), np.concatenate(maps), np.concatenate(fixations)


def mean_training_map(salmaps: SalmapsReader, episodes: Iterable[int]) -> np.ndarray:
    total, count = None, 0
    for index in episodes:
        sal = salmaps.load(index)
        valid = np.asarray(sal.valid, dtype=bool)
        if valid.any():
            s = sal.maps[valid].astype(np.float64).sum(axis=0)
            total = s if total is None else total + s
            count += int(valid.sum())
    if total is None:
        raise ValueError("no training frame with valid gaze for the mean-map baseline")
    return (total / count).astype(np.float32)


def score_maps(predictions: np.ndarray, maps: np.ndarray, fixations: np.ndarray) -> dict:
    """Mean of each metric over frames; ``predictions`` (N, H, W) or one (H, W) for all."""
    sums = dict.fromkeys(METRICS, 0.0)
    for i in range(len(maps)):
        pred = predictions if predictions.ndim == 2 else predictions[i]
        for name, value in all_metrics(pred, maps[i], fixations[i : i + 1]).items():
            sums[name] += value
    return {name: sums[name] / len(maps) for name in METRICS}


def baseline_scores(maps: np.ndarray, fixations: np.ndarray, train_mean: np.ndarray) -> dict:
    h, w = maps.shape[1:]
    return {
        "uniform": score_maps(np.ones((h, w), np.float32), maps, fixations),
        "centre prior": score_maps(centre_prior(h, w), maps, fixations),
        "mean training map": score_maps(train_mean, maps, fixations),
    }
