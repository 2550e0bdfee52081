"""Reader of the episode dataset format (docs/FORMAT.md); it never writes.

What it reads is checked (cheaply: dtype, shape, finite values, ranges) against
``meta/info.json`` (:class:`gazedrive.data.info.DatasetInfo`); anything else raises a
one-line GazedriveError naming the file and field. ``meta/episodes.parquet`` is an index
rebuilt from the episodes' own metadata (:func:`build_index`), never the only copy of
anything.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from gazedrive import constants
from gazedrive.data.checks import check_frames, check_table, check_track
from gazedrive.data.episode import INDEX_COLUMNS, Episode
from gazedrive.data.episode_index import build_index, read_episode_meta
from gazedrive.data.episode_index import (  # sim.collect imports it from here
    episode_data_files as episode_data_files,
)
from gazedrive.data.folders import episode_name
from gazedrive.data.info import DatasetInfo
from gazedrive.data.read_errors import NPZ_ERRORS, PARQUET_ERRORS, TO_PANDAS_ERRORS, reason
from gazedrive.errors import GazedriveError


class DatasetReader:
    """Read-only access to a dataset root; every load returns plain numpy / pandas.

    It never writes: a missing ``meta/episodes.parquet`` is computed in memory. What it
    reads is checked against ``meta/info.json`` (cheaply: dtype, shape, finite values,
    ranges); anything else raises a one-line GazedriveError naming the file and field.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.dataset_info = DatasetInfo.read(self.root)
        self.frame_shape = self.dataset_info.frame_shape

    @property
    def index_path(self) -> Path:
        return self.root / constants.META_DIR / constants.EPISODES_FILE

    def read_index(self) -> pd.DataFrame:
        """meta/episodes.parquet as stored, checked; GazedriveError if missing or damaged."""
        path = self.index_path
        if not path.is_file():
            raise GazedriveError(f"{path}: missing (the episode index, rebuilt by collect)")
        try:
            df = pq.read_table(path).to_pandas()
        except TO_PANDAS_ERRORS as exc:
            raise GazedriveError(f"{path}: corrupt episode index ({reason(exc)})") from exc
        missing = [c for c in INDEX_COLUMNS if c not in df.columns]
        if missing:
            raise GazedriveError(f"{path}: episode index lacks column(s) {', '.join(missing)}")
        if not len(df):
            return df  # an empty index has no column types to check
        indices = df[constants.EPISODE_INDEX]
        if not pd.api.types.is_integer_dtype(indices) or (indices < 0).any():
            raise GazedriveError(
                f"{path}: column {constants.EPISODE_INDEX!r} is {indices.dtype}; expected whole numbers ≥ 0"
            )
        lengths = df["length"]
        if not pd.api.types.is_integer_dtype(lengths) or (lengths < 0).any():
            raise GazedriveError(
                f"{path}: column 'length' is {lengths.dtype}; expected whole numbers ≥ 0"
            )
        if not df["split"].isin([constants.SPLIT_TRAIN, constants.SPLIT_TEST]).all():
            raise GazedriveError(f"{path}: column 'split' must be 'train' or 'test'")
        return df

    @property
    def episodes(self) -> pd.DataFrame:
        """The episode index: meta/episodes.parquet, or, when it is missing or damaged,
        the same table computed in memory from the episodes' own metadata (never written:
        ``rebuild_index`` is the writer's job)."""
        if self.index_path.is_file():
            try:
                return self.read_index()
            except GazedriveError:
                pass  # the index is derived data: the episodes themselves are the truth
        return build_index(self.root)

    def episode_indices(self, split: str | None = None) -> list[int]:
        eps = self.episodes
        if split is not None:
            eps = eps[eps["split"] == split]
        return [int(i) for i in eps[constants.EPISODE_INDEX]]

    def _path(self, sub: str, index: int, suffix: str) -> Path:
        path = self.root / sub / f"{episode_name(index)}{suffix}"
        if not path.is_file():
            raise GazedriveError(f"{path}: episode {index} is missing from {self.root}")
        return path

    def load_table(self, index: int) -> pd.DataFrame:
        path = self._path(constants.DATA_DIR, index, ".parquet")
        try:
            table = pq.read_table(path)
            _ = table.column_names  # decodes every name: a damaged one fails here
        except PARQUET_ERRORS as exc:
            raise GazedriveError(f"{path}: corrupt episode data file ({reason(exc)})") from exc
        check_table(path, table)
        try:
            return table.to_pandas()
        except TO_PANDAS_ERRORS as exc:
            raise GazedriveError(f"{path}: corrupt episode data file ({reason(exc)})") from exc

    def load_meta(self, index: int) -> dict[str, Any]:
        return read_episode_meta(self._path(constants.DATA_DIR, index, ".parquet"))

    def _load_npz(self, index: int, key: str) -> np.ndarray:
        path = self._path(constants.FRAMES_DIR, index, ".npz")
        try:
            with np.load(path, allow_pickle=False) as npz:
                if not isinstance(npz, np.lib.npyio.NpzFile):
                    raise ValueError("not an npz archive")
                value = npz[key]
        except AttributeError as exc:  # np.load gave a plain array (a .npy file), no context
            raise GazedriveError(f"{path}: corrupt frames file, not an npz archive") from exc
        except NPZ_ERRORS as exc:
            raise GazedriveError(
                f"{path}: corrupt frames file, cannot read {key!r} ({reason(exc)})"
            ) from exc
        if key == "frames":
            check_frames(path, value, self.frame_shape)
        elif key == "track":
            check_track(path, value)
        return value

    def load_frames(self, index: int) -> np.ndarray:
        return self._load_npz(index, "frames")

    def load_track(self, index: int) -> np.ndarray:
        return self._load_npz(index, "track")

    def load_episode(self, index: int) -> Episode:
        table = self.load_table(index)
        meta = self.load_meta(index)
        frames = self.load_frames(index)
        if len(frames) != len(table):
            raise GazedriveError(
                f"{self.root / constants.FRAMES_DIR / episode_name(index)}.npz: {len(frames)} frames "
                f"but the data file has {len(table)} rows"
            )
        return Episode(frames, table, self.load_track(index), meta)

    def iter_frames(self, index: int) -> Iterator[tuple[np.ndarray, np.ndarray, float]]:
        """Yield (frame, action [steer, gas, brake], timestamp) for each frame of an episode."""
        ep = self.load_episode(index)
        actions, times = ep.actions, ep.timestamps
        for i in range(len(ep.frames)):
            yield ep.frames[i], actions[i], float(times[i])
