"""In-memory training data: uint8 frame tensors, labels, saliency targets, and batch plans.

Training reads whole episodes once into uint8 tensors (HUD rows already zero) and indexes
them by batch; the float conversion happens per batch (see
:func:`gazedrive.data.frames.frames_to_input`). There is no per-item ``__getitem__`` in
the hot path: a batch is one ``index_select`` per tensor.

Splits are by episode. Episodes whose split is ``"test"`` are never loaded by training;
the other ("train") episodes are divided 80/20 into fit and validation episodes by a
fixed, seeded shuffle of their indices (``split_seed``, independent of the training seed, so
every model trained on one dataset validates on the same episodes).

Saliency maps are read from ``<root>/salmaps/<hash>/`` (docs/FORMAT.md) by
:class:`SalmapsReader`.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from gazedrive import constants as K
from gazedrive.data.frames import hud_rows, model_frames
from gazedrive.data.store import DatasetReader, episode_name
from gazedrive.errors import GazedriveError
from gazedrive.io import TMP_PREFIX

SALMAP_KEYS = K.SALMAP_KEYS


def split_episodes(
    reader: DatasetReader, val_fraction: float = 0.2, split_seed: int = 0
) -> tuple[list[int], list[int]]:
    """(fit, validation) episode indices from the non-test episodes; never the test split."""
    candidates = sorted(reader.episode_indices(K.SPLIT_TRAIN))
    if len(candidates) < 2:
        raise GazedriveError(
            f"{reader.root}: training needs at least 2 non-test episodes (one to fit, one to "
            f"validate), found {len(candidates)}; collect more episodes"
        )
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
    rows = dataset_hud_rows(reader)
    frames, actions, speeds, ids = [], [], [], []
    for i in tqdm(episodes, desc="loading episodes", disable=not progress, leave=False):
        ep = reader.load_episode(i)
        if K.SPEED not in ep.table.columns:
            raise GazedriveError(
                f"{reader.root / K.DATA_DIR / episode_name(i)}.parquet: missing column {K.SPEED!r}"
            )
        frames.append(model_frames(ep.frames, rows))
        actions.append(ep.actions)
        speeds.append(ep.table[K.SPEED].to_numpy(np.float32))
        ids.append(np.full(len(ep.frames), i, np.int32))
    return {
        "frames": torch.cat(frames),
        "actions": torch.from_numpy(np.concatenate(actions).astype(np.float32)),
        "speed": torch.from_numpy(np.concatenate(speeds)),
        "episode": torch.from_numpy(np.concatenate(ids)),
    }


@dataclass
class SalmapEpisode:
    maps: np.ndarray  # float16 (T, H, W), peak 1, zeros where not valid
    gaze: np.ndarray  # float32 (T, 2)
    valid: np.ndarray  # bool (T,)
    aug_frames: np.ndarray  # uint8 (M, H, W, 3)
    aug_maps: np.ndarray  # float16 (M, H, W)
    aug_gaze: np.ndarray  # float32 (M, 2)
    aug_source: np.ndarray  # int32 (M,)
    aug_corner: np.ndarray  # int8 (M,)


class SalmapsReader:
    """One ``salmaps/<hash>/`` folder: chosen by hash (or unique prefix), else the only or the
    newest complete one (a folder is complete once its ``config.json`` exists)."""

    def __init__(self, root: str | Path, config_hash: str | None = None) -> None:
        self.root = Path(root)
        self.folder = resolve_salmaps_folder(self.root, config_hash)
        self.hash = self.folder.name
        path = self.folder / "config.json"
        try:
            self.config: dict[str, Any] = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise GazedriveError(f"{path}: cannot read the saliency config ({exc})") from exc

    def episode_indices(self) -> list[int]:
        return sorted(
            int(p.stem[3:])
            for p in self.folder.glob("ep_*.npz")
            if not p.name.startswith(TMP_PREFIX)
        )

    def load(
        self, index: int, frame_shape: tuple[int, int] | None = None, length: int | None = None
    ) -> SalmapEpisode:
        """Read and check one episode's maps; ``frame_shape`` (H, W) and ``length`` T, when
        given, must match the episode's frames."""
        path = self.folder / f"{episode_name(index)}.npz"
        if not path.is_file():
            raise GazedriveError(
                f"{path}: no saliency maps for episode {index} (run `gazedrive salmaps`)"
            )
        try:
            with np.load(path, allow_pickle=False) as npz:
                missing = [k for k in SALMAP_KEYS if k not in npz.files]
                if missing:
                    raise GazedriveError(
                        f"{path}: missing array(s) {', '.join(missing)}; expected {', '.join(SALMAP_KEYS)}"
                    )
                arrays = {k: npz[k] for k in SALMAP_KEYS}
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise GazedriveError(f"{path}: corrupt saliency file ({exc})") from exc
        episode = SalmapEpisode(**arrays)
        _check_salmaps(path, episode, frame_shape, length)
        return episode


def _check_salmaps(
    path: Path, ep: SalmapEpisode, frame_shape: tuple[int, int] | None, length: int | None
) -> None:
    def fail(key: str, expected: str, got: Any) -> None:
        raise GazedriveError(f"{path}: array {key!r} should be {expected}, got {got}")

    if ep.maps.ndim != 3 or not np.issubdtype(ep.maps.dtype, np.floating):
        fail("maps", "float16 (T, H, W)", f"{ep.maps.dtype} {ep.maps.shape}")
    t, h, w = ep.maps.shape
    if length is not None and t != length:
        fail("maps", f"{length} maps (one per frame)", t)
    if frame_shape is not None and (h, w) != tuple(frame_shape):
        fail("maps", f"frame resolution {frame_shape}", (h, w))
    if ep.valid.shape != (t,) or ep.valid.dtype != np.bool_:
        fail("valid", f"bool ({t},)", f"{ep.valid.dtype} {ep.valid.shape}")
    m = len(ep.aug_maps)
    if ep.aug_frames.shape != (m, h, w, 3) or ep.aug_frames.dtype != np.uint8:
        fail(
            "aug_frames",
            f"uint8 ({m}, {h}, {w}, 3)",
            f"{ep.aug_frames.dtype} {ep.aug_frames.shape}",
        )
    if ep.aug_maps.shape != (m, h, w):
        fail("aug_maps", f"({m}, {h}, {w})", ep.aug_maps.shape)
    if ep.aug_source.shape != (m,):
        fail("aug_source", f"({m},)", ep.aug_source.shape)
    if not np.all(np.isfinite(ep.maps)):
        fail("maps", "finite values", "NaN or inf")


def resolve_salmaps_folder(root: Path, config_hash: str | None) -> Path:
    base = root / K.SALMAPS_DIR
    folders = sorted(p for p in base.glob("*") if p.is_dir() and (p / "config.json").is_file())
    if not folders:
        raise GazedriveError(
            f"{base}: no saliency maps found (run `gazedrive salmaps` on {root} first)"
        )
    if config_hash:
        matches = [p for p in folders if p.name.startswith(config_hash)]
        if len(matches) != 1:
            names = ", ".join(p.name for p in folders)
            what = "no" if not matches else "more than one"
            raise GazedriveError(
                f"{base}: {what} salmaps folder matches {config_hash!r}; have {names}"
            )
        return matches[0]
    return max(folders, key=lambda p: ((p / "config.json").stat().st_mtime, p.name))


def dataset_hud_rows(reader: DatasetReader) -> int:
    """The dataset's HUD rows (meta/info.json ``hud_rows``; CarRacing's 12 of 96 if absent)."""
    rows = reader.info.get("hud_rows")
    if rows is None:
        shape = reader.info.get("frame_shape") or [96, 96, 3]
        return hud_rows(int(shape[0]))
    return int(rows)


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
    rows = dataset_hud_rows(reader)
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
