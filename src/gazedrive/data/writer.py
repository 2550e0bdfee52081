"""Writer of the episode dataset format (docs/FORMAT.md).

One file set per episode, each written to a temporary name and renamed, with the data
parquet written last: an episode exists exactly when its data file does, so a crash loses at
most the episode being written. ``meta/episodes.parquet`` is an index rebuilt from the
episodes' own metadata; ``meta/info.json`` is written by :func:`gazedrive.data.info.write_info`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from gazedrive import constants
from gazedrive.data.episode import Episode
from gazedrive.data.episode_index import build_index
from gazedrive.data.folders import episode_name
from gazedrive.data.info import DatasetInfo, write_info
from gazedrive.io import atomic_path, remove_stale_temporaries


class DatasetWriter:
    """Creates a dataset root and writes whole episodes into it atomically."""

    def __init__(self, root: str | Path, info: DatasetInfo) -> None:
        if not isinstance(info, DatasetInfo):
            raise TypeError(f"info must be a DatasetInfo, got {type(info).__name__}")
        self.root = Path(root)
        for sub in (constants.META_DIR, constants.DATA_DIR, constants.FRAMES_DIR):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.root)
        self.info = info
        write_info(self.root, info)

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
    with atomic_path(root / constants.FRAMES_DIR / f"{name}.npz") as tmp:
        # np.savez_compressed appends .npz to names without it; the temp name already has it.
        np.savez_compressed(tmp, frames=episode.frames, track=episode.track.astype(np.float64))
    meta = {constants.EPISODE_INDEX: index, "length": n, **episode.meta}
    table = pa.Table.from_pandas(episode.table, preserve_index=False)
    table = table.replace_schema_metadata({constants.PARQUET_META_KEY: json.dumps(meta)})
    with atomic_path(root / constants.DATA_DIR / f"{name}.parquet") as tmp:
        pq.write_table(table, tmp)


def rebuild_index(root: str | Path) -> pd.DataFrame:
    """Recreate meta/episodes.parquet from the metadata of every complete episode."""
    root = Path(root)
    df = build_index(root)
    with atomic_path(root / constants.META_DIR / constants.EPISODES_FILE) as tmp:
        df.to_parquet(tmp, index=False)
    return df
