"""Training data: uint8 frames, labels, saliency targets (in memory or on disk), batch plans.

Training reads whole episodes once into uint8 tensors (HUD rows already zero) and indexes
them by batch; the float conversion happens per batch (see
:func:`gazedrive.data.frames.frames_to_input`). There is no per-item ``__getitem__`` in
the hot path: a batch is one ``index_select`` per tensor.

A dataset larger than the memory budget (:func:`choose_storage`) is written once, episode
by episode, into the uncompressed row cache (:mod:`gazedrive.data.rowcache`) and its large
columns (frames, targets, maps) are :class:`DiskRows`, whose ``index_select`` reads only
the batch's rows: the same values in the same order, so training is bit-identical.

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
import os
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from gazedrive import constants
from gazedrive.data.folders import episode_name
from gazedrive.data.frames import model_frames
from gazedrive.data.reader import DatasetReader
from gazedrive.data.rowcache import ENV_CACHE_DIR, DiskRows, RowCache, cache_folder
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


Column = torch.Tensor | DiskRows  # a tensor in memory, or rows read from the cache by batch


def _driving_episode(reader: DatasetReader, i: int) -> dict[str, torch.Tensor | np.ndarray]:
    rows = reader.dataset_info.hud_rows
    ep = reader.load_episode(i)
    if constants.SPEED not in ep.table.columns:
        raise GazedriveError(
            f"{reader.root / constants.DATA_DIR / episode_name(i)}.parquet: missing column {constants.SPEED!r}"
        )
    return {
        "frames": model_frames(ep.frames, rows),
        "actions": ep.actions.astype(np.float32),
        "speed": ep.table[constants.SPEED].to_numpy(np.float32),
        "episode": np.full(len(ep.frames), i, np.int32),
    }


def load_driving(
    reader: DatasetReader,
    episodes: list[int],
    progress: bool = False,
    cache: Path | None = None,
) -> dict[str, Column]:
    """frames uint8 (N, 96, 96, 3) as the models see them (HUD zeroed, resized when the
    camera renders another size), actions float32 (N, 3), the car's measured speed float32
    (N,) in world units/s, episode int32. With ``cache`` (a :func:`rowcache.cache_folder`)
    the frames stay on disk (:class:`DiskRows`): the same values, read batch by batch."""
    desc = "loading episodes"
    if cache is not None:
        recipe = {"rows": "driving", "hud_rows": reader.dataset_info.hud_rows}

        def sources(i: int) -> list[Path]:
            return [_data_file(reader, i), _frames_file(reader, i)]

        def build(i: int) -> dict[str, torch.Tensor | np.ndarray]:
            return _driving_episode(reader, i)

        return _cached(cache, recipe, episodes, sources, build, desc, progress)
    parts = [_driving_episode(reader, i) for i in _bar(episodes, desc, progress)]
    return {
        "frames": torch.cat([p["frames"] for p in parts]),
        "actions": torch.from_numpy(np.concatenate([p["actions"] for p in parts])),
        "speed": torch.from_numpy(np.concatenate([p["speed"] for p in parts])),
        "episode": torch.from_numpy(np.concatenate([p["episode"] for p in parts])),
    }


def downsample_maps(maps: np.ndarray, size: int) -> torch.Tensor:
    """(N, H, W) → (N, size, size) float32 by area resampling (block means when size divides
    H and W, as for 96 → 48)."""
    x = torch.from_numpy(maps.astype(np.float32)).unsqueeze(1)
    return F.adaptive_avg_pool2d(x, size)[:, 0].contiguous()


def _saliency_episode(
    reader: DatasetReader, salmaps: SalmapsReader, i: int, target_size: int, include_aug: bool
) -> dict[str, torch.Tensor]:
    """One episode's frames with valid gaze (then, with ``include_aug``, its corner crops)
    and their targets."""
    rows = reader.dataset_info.hud_rows
    raw = reader.load_frames(i)
    ep = salmaps.load(i, frame_shape=raw.shape[1:3], length=len(raw))
    keep = ep.valid & (ep.maps.reshape(len(raw), -1).max(1) > 0)
    frames = [model_frames(raw[keep], rows)]
    targets = [downsample_maps(ep.maps[keep], target_size)]
    if include_aug and len(ep.aug_frames):
        frames.append(model_frames(ep.aug_frames, rows))
        targets.append(downsample_maps(ep.aug_maps, target_size))
    return {"frames": torch.cat(frames), "targets": torch.cat(targets)}


def load_saliency(
    reader: DatasetReader,
    salmaps: SalmapsReader,
    episodes: list[int],
    target_size: int = 48,
    include_aug: bool = False,
    progress: bool = False,
    cache: Path | None = None,
) -> dict[str, Column]:
    """RoadSal data: frames uint8 (N, 96, 96, 3) as the models see them and targets float32
    (N, s, s): the frame-resolution maps area-resampled to s × s.

    Frames without valid gaze (all-zero maps) are left out; with ``include_aug`` the
    central-bias corner crops of section 2.2 are added after each episode's frames. With
    ``cache`` both stay on disk (:class:`DiskRows`), the same values.
    """
    desc = "loading saliency"

    def build(i: int) -> dict[str, torch.Tensor]:
        return _saliency_episode(reader, salmaps, i, target_size, include_aug)

    if cache is not None:
        recipe = {
            "rows": "saliency",
            "hud_rows": reader.dataset_info.hud_rows,
            "salmaps": salmaps.hash,
            "target_size": target_size,
            "include_aug": include_aug,
        }

        def sources(i: int) -> list[Path]:
            return [_frames_file(reader, i), _salmaps_file(salmaps, i)]

        data = _cached(cache, recipe, episodes, sources, build, desc, progress)
    else:
        parts = [build(i) for i in _bar(episodes, desc, progress)]
        data = {k: torch.cat([p[k] for p in parts]) for k in ("frames", "targets")} if parts else {}
    if not data or data_size(data) == 0:
        raise GazedriveError(f"{salmaps.folder}: no frame with valid gaze in episodes {episodes}")
    return data


def _gaze_episode(
    reader: DatasetReader, salmaps: SalmapsReader, i: int, size: int
) -> dict[str, torch.Tensor]:
    length = len(reader.load_table(i))
    ep = salmaps.load(i, frame_shape=tuple(reader.frame_shape[:2]), length=length)
    valid = torch.from_numpy(ep.valid)[:, None, None]
    return {"gaze": (downsample_maps(ep.maps, size) * valid).to(torch.float16)}


def load_gaze_maps(
    reader: DatasetReader,
    salmaps: SalmapsReader,
    episodes: list[int],
    size: int = 96,
    progress: bool = False,
    cache: Path | None = None,
) -> Column:
    """The true gaze map of every frame of ``episodes``, in :func:`load_driving`'s row order:
    float16 (N, size, size), area-resampled, all zero where a frame has no valid gaze."""
    desc = "loading gaze maps"

    def build(i: int) -> dict[str, torch.Tensor]:
        return _gaze_episode(reader, salmaps, i, size)

    if cache is not None and episodes:
        recipe = {"rows": "gaze", "salmaps": salmaps.hash, "size": size}

        def sources(i: int) -> list[Path]:
            return [_data_file(reader, i), _salmaps_file(salmaps, i)]

        return _cached(cache, recipe, episodes, sources, build, desc, progress)["gaze"]
    maps = [build(i)["gaze"] for i in _bar(episodes, desc, progress)]
    return torch.cat(maps) if maps else torch.zeros(0, size, size, dtype=torch.float16)


def _bar(episodes: list[int], desc: str, progress: bool):
    return tqdm(episodes, desc=desc, disable=not progress, leave=False)


def _data_file(reader: DatasetReader, i: int) -> Path:
    return reader.root / constants.DATA_DIR / f"{episode_name(i)}.parquet"


def _frames_file(reader: DatasetReader, i: int) -> Path:
    return reader.root / constants.FRAMES_DIR / f"{episode_name(i)}.npz"


def _salmaps_file(salmaps: SalmapsReader, i: int) -> Path:
    return salmaps.folder / f"{episode_name(i)}.npz"


def _cached(
    cache: Path,
    recipe: dict[str, Any],
    episodes: list[int],
    sources: Callable[[int], list[Path]],
    build: Callable[[int], dict[str, torch.Tensor | np.ndarray]],
    desc: str,
    progress: bool,
) -> dict[str, Column]:
    """The episodes' rows from the row cache, each episode built (one at a time: bounded
    memory) where its entry is missing or stale."""
    rows = RowCache(cache, recipe)

    def arrays(i: int) -> dict[str, np.ndarray]:
        return {k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in build(i).items()}

    headers = [
        rows.entry(i, sources(i), lambda i=i: arrays(i)) for i in _bar(episodes, desc, progress)
    ]
    return rows.columns(episodes, headers) if headers else {}


# --- in memory or on disk ----------------------------------------------------------------


def available_memory() -> int:
    """Bytes of RAM available to a new allocation (MemAvailable: free + reclaimable cache)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


AUTO_MEMORY_SHARE = 0.5  # --memory-budget-gb unset: in memory up to half the available RAM


def choose_storage(
    root: Path, data_bytes: int, budget_gb: float
) -> tuple[Path | None, dict[str, Any]]:
    """Whether training holds its arrays (``data_bytes``, estimated) in memory or reads them
    from the row cache: the cache folder (None: in memory) and what to record of the choice."""
    budget = budget_gb * 1e9 if budget_gb > 0 else AUTO_MEMORY_SHARE * available_memory()
    record: dict[str, Any] = {
        "storage": "memory",
        "data_gb": round(data_bytes / 1e9, 3),
        "budget_gb": round(budget / 1e9, 3),
        "budget": "given" if budget_gb > 0 else f"auto ({AUTO_MEMORY_SHARE:g} of available RAM)",
    }
    if data_bytes <= budget:
        return None, record
    folder = cache_folder(root)
    if folder is None:
        warnings.warn(
            f"{root}: training data ({data_bytes / 1e9:.2f} GB) exceeds the memory budget "
            f"({budget / 1e9:.2f} GB) but no row cache folder is writable (the dataset's, "
            f"${ENV_CACHE_DIR} or ~/.cache/gazedrive); loading it into memory",
            stacklevel=2,
        )
        return None, {**record, "note": "no writable cache folder"}
    return folder, {**record, "storage": "disk", "cache": str(folder)}


def episode_rows(reader: DatasetReader, episodes: list[int]) -> int:
    """Frames in ``episodes``, from the episode index (no frame is read)."""
    eps = reader.episodes
    lengths = eps.set_index(constants.EPISODE_INDEX)["length"]
    return int(sum(int(lengths[i]) for i in episodes))


def crop_rows(salmaps: SalmapsReader, episodes: list[int]) -> int:
    """Corner crops in ``episodes``' salmaps files, from their array headers (nothing is
    decompressed beyond the header)."""
    total = 0
    for i in episodes:
        path = _salmaps_file(salmaps, i)
        try:
            with zipfile.ZipFile(path) as archive, archive.open("aug_frames.npy") as f:
                version = np.lib.format.read_magic(f)
                read = (
                    np.lib.format.read_array_header_1_0
                    if version == (1, 0)
                    else np.lib.format.read_array_header_2_0
                )
                shape, _, _ = read(f)
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            raise GazedriveError(f"{path}: cannot read array 'aug_frames' ({exc})") from exc
        total += int(shape[0])
    return total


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


def take(data: dict[str, Column], indices: torch.Tensor) -> dict[str, torch.Tensor]:
    """One batch: an ``index_select`` per column (uint8 frames stay uint8; a
    :class:`DiskRows` column reads just those rows)."""
    return {k: v.index_select(0, indices) for k, v in data.items()}


def data_size(data: dict[str, Column]) -> int:
    return len(next(iter(data.values())))
