"""Writer and reader of the episode dataset format (docs/FORMAT.md).

One file set per episode, each written to a temporary name and renamed, with the data
parquet written last: an episode exists exactly when its data file does, so a crash loses at
most the episode being written. ``meta/episodes.parquet`` is an index rebuilt from the
episodes' own metadata, never the only copy of anything.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from gazedrive import constants as K
from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_path, remove_stale_temporaries, write_json


def episode_name(index: int) -> str:
    return f"ep_{index:06d}"


def split_for_episode(index: int) -> str:
    """Held-out test split by episode (track): every fifth episode, stable as data grows.

    Splitting by frame would leak near-identical neighbouring frames into the test set.
    """
    return K.SPLIT_TEST if index % 5 == 4 else K.SPLIT_TRAIN


@dataclass
class Episode:
    """One recorded drive: frames, per-frame table, track centre line and metadata."""

    frames: np.ndarray  # (T, H, W, 3) uint8, raw as rendered (HUD included)
    table: pd.DataFrame  # one row per frame, columns from gazedrive.constants
    track: np.ndarray  # (N, 4): alpha, beta, x, y of the centre line, in driving order
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def actions(self) -> np.ndarray:
        return self.table[list(K.ACTION_COLUMNS)].to_numpy(np.float32)

    @property
    def timestamps(self) -> np.ndarray:
        return self.table[K.TIMESTAMP].to_numpy(np.float64)


class DatasetWriter:
    """Creates a dataset root and writes whole episodes into it atomically."""

    def __init__(self, root: str | Path, info: dict[str, Any]) -> None:
        self.root = Path(root)
        for sub in (K.META_DIR, K.DATA_DIR, K.FRAMES_DIR):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.root)
        info = {"format_version": K.FORMAT_VERSION, **info}
        write_json(self.root / K.META_DIR / K.INFO_FILE, info)

    def write_episode(self, index: int, episode: Episode) -> None:
        write_episode(self.root, index, episode)

    def rebuild_index(self) -> pd.DataFrame:
        return rebuild_index(self.root)


def write_episode(root: str | Path, index: int, episode: Episode) -> None:
    """Write frames, then the data table (the commit point) of one episode."""
    root = Path(root)
    name = episode_name(index)
    n = len(episode.table)
    if episode.frames.shape[0] != n:
        raise ValueError(f"{name}: {episode.frames.shape[0]} frames but {n} table rows")
    if episode.frames.dtype != np.uint8 or episode.frames.ndim != 4:
        raise ValueError(f"{name}: frames must be uint8 (T, H, W, 3), got {episode.frames.dtype}")
    with atomic_path(root / K.FRAMES_DIR / f"{name}.npz") as tmp:
        # np.savez_compressed appends .npz to names without it; the temp name already has it.
        np.savez_compressed(tmp, frames=episode.frames, track=episode.track.astype(np.float64))
    meta = {K.EPISODE_INDEX: index, "length": n, **episode.meta}
    table = pa.Table.from_pandas(episode.table, preserve_index=False)
    table = table.replace_schema_metadata({K.PARQUET_META_KEY: json.dumps(meta)})
    with atomic_path(root / K.DATA_DIR / f"{name}.parquet") as tmp:
        pq.write_table(table, tmp)


def rebuild_index(root: str | Path) -> pd.DataFrame:
    """Recreate meta/episodes.parquet from the metadata of every complete episode."""
    root = Path(root)
    rows = []
    for path in sorted((root / K.DATA_DIR).glob("ep_*.parquet")):
        meta = read_episode_meta(path)
        if not (root / K.FRAMES_DIR / f"{episode_name(meta[K.EPISODE_INDEX])}.npz").exists():
            continue
        meta.setdefault("split", split_for_episode(meta[K.EPISODE_INDEX]))
        # The index is a flat table: nested metadata (markers, params) stays in the episode file.
        rows.append({k: v for k, v in meta.items() if isinstance(v, (int, float, str, bool))})
    columns = [K.EPISODE_INDEX, "seed", "length", "return", "lap_finished", "split"]
    df = pd.DataFrame(rows, columns=None if rows else columns)
    df = df.reindex(columns=columns + [c for c in df.columns if c not in columns])
    with atomic_path(root / K.META_DIR / K.EPISODES_FILE) as tmp:
        df.to_parquet(tmp, index=False)
    return df


def read_episode_meta(data_file: Path) -> dict[str, Any]:
    try:
        schema = pq.read_schema(data_file)
        raw = (schema.metadata or {})[K.PARQUET_META_KEY]
        return json.loads(raw)
    except (pa.ArrowInvalid, OSError, KeyError, json.JSONDecodeError) as exc:
        raise GazedriveError(f"{data_file}: not a readable gazedrive episode file ({exc})") from exc


class DatasetReader:
    """Read-only access to a dataset root; every load returns plain numpy / pandas."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        info_path = self.root / K.META_DIR / K.INFO_FILE
        if not info_path.is_file():
            raise GazedriveError(f"{self.root}: not a gazedrive dataset (missing {info_path})")
        try:
            self.info: dict[str, Any] = json.loads(info_path.read_text())
        except json.JSONDecodeError as exc:
            raise GazedriveError(f"{info_path}: invalid JSON ({exc})") from exc
        version = self.info.get("format_version")
        if version != K.FORMAT_VERSION:
            raise GazedriveError(
                f"{info_path}: format_version is {version!r}, this gazedrive reads {K.FORMAT_VERSION}"
            )

    @property
    def episodes(self) -> pd.DataFrame:
        index = self.root / K.META_DIR / K.EPISODES_FILE
        if not index.is_file():
            return rebuild_index(self.root)
        return pd.read_parquet(index)

    def episode_indices(self, split: str | None = None) -> list[int]:
        eps = self.episodes
        if split is not None:
            eps = eps[eps["split"] == split]
        return [int(i) for i in eps[K.EPISODE_INDEX]]

    def _path(self, sub: str, index: int, suffix: str) -> Path:
        path = self.root / sub / f"{episode_name(index)}{suffix}"
        if not path.is_file():
            raise GazedriveError(f"{path}: episode {index} is missing from {self.root}")
        return path

    def load_table(self, index: int) -> pd.DataFrame:
        path = self._path(K.DATA_DIR, index, ".parquet")
        try:
            table = pq.read_table(path)
        except (pa.ArrowInvalid, OSError) as exc:
            raise GazedriveError(f"{path}: corrupt episode data file ({exc})") from exc
        missing = [c for c in (K.TIMESTAMP, *K.ACTION_COLUMNS) if c not in table.column_names]
        if missing:
            raise GazedriveError(f"{path}: missing column(s) {', '.join(missing)}")
        return table.to_pandas()

    def load_meta(self, index: int) -> dict[str, Any]:
        return read_episode_meta(self._path(K.DATA_DIR, index, ".parquet"))

    def _load_npz(self, index: int, key: str) -> np.ndarray:
        path = self._path(K.FRAMES_DIR, index, ".npz")
        try:
            with np.load(path, allow_pickle=False) as npz:
                return npz[key]
        except (zipfile.BadZipFile, OSError, ValueError, KeyError, EOFError) as exc:
            raise GazedriveError(
                f"{path}: corrupt frames file, cannot read {key!r} ({exc})"
            ) from exc

    def load_frames(self, index: int) -> np.ndarray:
        return self._load_npz(index, "frames")

    def load_track(self, index: int) -> np.ndarray:
        return self._load_npz(index, "track")

    def load_episode(self, index: int) -> Episode:
        table = self.load_table(index)
        frames = self.load_frames(index)
        if len(frames) != len(table):
            raise GazedriveError(
                f"{self.root / K.FRAMES_DIR / episode_name(index)}.npz: {len(frames)} frames "
                f"but the data file has {len(table)} rows"
            )
        return Episode(frames, table, self.load_track(index), self.load_meta(index))

    def iter_frames(self, index: int) -> Iterator[tuple[np.ndarray, np.ndarray, float]]:
        """Yield (frame, action [steer, gas, brake], timestamp) for each frame of an episode."""
        ep = self.load_episode(index)
        actions, times = ep.actions, ep.timestamps
        for i in range(len(ep.frames)):
            yield ep.frames[i], actions[i], float(times[i])
