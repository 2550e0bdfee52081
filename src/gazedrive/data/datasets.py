"""In-memory training data: uint8 frame tensors, labels, saliency targets, and batch plans.

Training reads whole episodes once into uint8 tensors (HUD rows already zero) and indexes
them by batch; the float conversion happens per batch (see
:func:`gazedrive.data.frames.frames_to_input`). There is no per-item ``__getitem__`` in
the hot path: a batch is one ``index_select`` per tensor.

Splits are by episode. Episodes whose split is ``"test"`` are never loaded by training;
the other ("train") episodes are divided 80/20 into fit and validation episodes by a
fixed, seeded shuffle of their indices (``split_seed``, independent of the training seed, so
every model trained on one dataset validates on the same episodes). A dataset with a single
non-test episode (a person's first two drives, one held out) fits and validates on that one
episode: its validation loss is then a training loss, and the run's ``episodes`` say so.

Saliency maps are read from ``<root>/salmaps/<hash>/`` (docs/FORMAT.md) by
:class:`gazedrive.data.salmaps.SalmapsReader`.
"""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from gazedrive import constants
from gazedrive.data.folders import episode_name
from gazedrive.data.frames import model_frames
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError

if TYPE_CHECKING:  # annotations only: the reader lives in gazedrive.data.salmaps
    from gazedrive.data.salmaps import SalmapsReader


def split_episodes(
    reader: DatasetReader, val_fraction: float = 0.2, split_seed: int = 0
) -> tuple[list[int], list[int]]:
    """(fit, validation) episode indices from the non-test episodes; never the test split."""
    candidates = sorted(reader.episode_indices(constants.SPLIT_TRAIN))
    if not candidates:
        raise GazedriveError(
            f"{reader.root}: training needs a non-test episode, found none; collect more episodes"
        )
    if len(candidates) == 1:
        return candidates, candidates
    n_val = min(max(1, round(val_fraction * len(candidates))), len(candidates) - 1)
    order = np.random.default_rng(split_seed).permutation(len(candidates))
    val = sorted(candidates[i] for i in order[:n_val])
    fit = sorted(candidates[i] for i in order[n_val:])
    return fit, val


def load_driving(
    reader: DatasetReader, episodes: list[int], progress: bool = False
) -> dict[str, torch.Tensor]:
    """frames uint8 (N, 96, 96, 3) as the models see them (HUD zeroed, resized when the
    camera renders another size), actions float32 (N, 3), the car's measured speed float32
    (N,) in world units/s, episode int32."""
    rows = reader.dataset_info.hud_rows
    frames, actions, speeds, ids = [], [], [], []
    for i in tqdm(episodes, desc="loading episodes", disable=not progress, leave=False):
        ep = reader.load_episode(i)
        if constants.SPEED not in ep.table.columns:
            raise GazedriveError(
                f"{reader.root / constants.DATA_DIR / episode_name(i)}.parquet: missing column {constants.SPEED!r}"
            )
        frames.append(model_frames(ep.frames, rows))
        actions.append(ep.actions)
        speeds.append(ep.table[constants.SPEED].to_numpy(np.float32))
        ids.append(np.full(len(ep.frames), i, np.int32))
    return {
        "frames": torch.cat(frames),
        "actions": torch.from_numpy(np.concatenate(actions).astype(np.float32)),
        "speed": torch.from_numpy(np.concatenate(speeds)),
        "episode": torch.from_numpy(np.concatenate(ids)),
    }


def downsample_maps(maps: np.ndarray, size: int) -> torch.Tensor:
    """(N, H, W) → (N, size, size) float32 by area resampling (block means when size divides
    H and W, as for 96 → 48)."""
    x = torch.from_numpy(maps.astype(np.float32)).unsqueeze(1)
    return F.adaptive_avg_pool2d(x, size)[:, 0].contiguous()


def load_saliency(
    reader: DatasetReader,
    salmaps: SalmapsReader,
    episodes: list[int],
    target_size: int = 48,
    include_aug: bool = False,
    progress: bool = False,
) -> dict[str, torch.Tensor]:
    """RoadSal data: frames uint8 (N, 96, 96, 3) as the models see them and targets float32
    (N, s, s): the frame-resolution maps area-resampled to s × s.

    Frames without valid gaze (all-zero maps) are left out; with ``include_aug`` the
    central-bias corner crops of section 2.2 are added after each episode's frames.
    """
    rows = reader.dataset_info.hud_rows
    frames, targets = [], []
    for i in tqdm(episodes, desc="loading saliency", disable=not progress, leave=False):
        raw = reader.load_frames(i)
        ep = salmaps.load(i, frame_shape=raw.shape[1:3], length=len(raw))
        keep = ep.valid & (ep.maps.reshape(len(raw), -1).max(1) > 0)
        frames.append(model_frames(raw[keep], rows))
        targets.append(downsample_maps(ep.maps[keep], target_size))
        if include_aug and len(ep.aug_frames):
            frames.append(model_frames(ep.aug_frames, rows))
            targets.append(downsample_maps(ep.aug_maps, target_size))
    if not frames or sum(len(f) for f in frames) == 0:
        raise GazedriveError(f"{salmaps.folder}: no frame with valid gaze in episodes {episodes}")
    return {"frames": torch.cat(frames), "targets": torch.cat(targets)}


def load_gaze_maps(
    reader: DatasetReader,
    salmaps: SalmapsReader,
    episodes: list[int],
    size: int = 96,
    progress: bool = False,
) -> torch.Tensor:
    """The true gaze map of every frame of ``episodes``, in :func:`load_driving`'s row order:
    float16 (N, size, size), area-resampled, all zero where a frame has no valid gaze."""
    maps = []
    for i in tqdm(episodes, desc="loading gaze maps", disable=not progress, leave=False):
        length = len(reader.load_table(i))
        ep = salmaps.load(i, frame_shape=tuple(reader.frame_shape[:2]), length=length)
        valid = torch.from_numpy(ep.valid)[:, None, None]
        maps.append((downsample_maps(ep.maps, size) * valid).to(torch.float16))
    return torch.cat(maps) if maps else torch.zeros(0, size, size, dtype=torch.float16)


# --- batch plans -------------------------------------------------------------------------


def epoch_order(n: int, epoch: int, seed: int, shuffle: bool = True) -> torch.Tensor:
    """The sample order of one epoch: a function of (seed, epoch) only, so a resumed run
    replays exactly the order the interrupted one would have used."""
    if not shuffle:
        return torch.arange(n)
    digest = hashlib.sha256(f"gazedrive-order:{seed}:{epoch}".encode()).digest()
    generator = torch.Generator().manual_seed(
        int.from_bytes(digest[:8], "little") & ((1 << 63) - 1)
    )
    return torch.randperm(n, generator=generator)


def batch_indices(order: torch.Tensor, batch_size: int) -> list[torch.Tensor]:
    """Consecutive batches of the order; the last one may be smaller."""
    return list(torch.split(order, batch_size))


def shard(indices: torch.Tensor, rank: int, world: int) -> torch.Tensor:
    """This rank's contiguous share of a global batch (sizes differ by at most one)."""
    return torch.tensor_split(indices, world)[rank] if world > 1 else indices


def take(data: dict[str, torch.Tensor], indices: torch.Tensor) -> dict[str, torch.Tensor]:
    """One batch: an ``index_select`` per tensor (uint8 frames stay uint8)."""
    return {k: v.index_select(0, indices) for k, v in data.items()}


def data_size(data: dict[str, torch.Tensor]) -> int:
    return len(next(iter(data.values())))
