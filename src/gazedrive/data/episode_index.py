"""The episode index: the episodes' data files, their checked metadata, the index table built
from it (meta/episodes.parquet's content)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq

from gazedrive import constants
from gazedrive.data.episode import INDEX_COLUMNS, split_for_episode
from gazedrive.data.folders import episode_files, episode_name
from gazedrive.data.read_errors import PARQUET_ERRORS, reason
from gazedrive.errors import GazedriveError


def episode_data_files(root: str | Path) -> list[Path]:
    """The data files of a dataset's episodes (``.tmp-*`` leftovers are absent), sorted."""
    return episode_files(Path(root) / constants.DATA_DIR, ".parquet")


def build_index(root: str | Path) -> pd.DataFrame:
    """The episode index (meta/episodes.parquet's content), computed in memory."""
    root = Path(root)
    rows = []
    for path in episode_data_files(root):
        meta = read_episode_meta(path)
        if not (
            root / constants.FRAMES_DIR / f"{episode_name(meta[constants.EPISODE_INDEX])}.npz"
        ).exists():
            continue
        meta.setdefault("split", split_for_episode(meta[constants.EPISODE_INDEX]))
        # The index is a flat table: nested metadata (markers, params) stays in the episode file.
        rows.append({k: v for k, v in meta.items() if isinstance(v, (int, float, str, bool))})
    columns = list(INDEX_COLUMNS)
    df = pd.DataFrame(rows, columns=None if rows else columns)
    df = df.reindex(columns=columns + [c for c in df.columns if c not in columns])
    return df


def read_episode_meta(data_file: Path) -> dict[str, Any]:
    """The episode metadata of a data file (schema metadata key ``gazedrive``), checked."""
    data_file = Path(data_file)
    try:
        schema = pq.read_schema(data_file)
        raw = (schema.metadata or {}).get(constants.PARQUET_META_KEY)
        if raw is None:
            raise GazedriveError(
                f"{data_file}: not a gazedrive episode file (no 'gazedrive' schema metadata)"
            )
        meta = json.loads(raw)
    except (*PARQUET_ERRORS, RecursionError) as exc:
        # ValueError covers json's decode errors (also bytes that are not UTF-8)
        raise GazedriveError(
            f"{data_file}: not a readable gazedrive episode file ({reason(exc)})"
        ) from exc
    if not isinstance(meta, dict):
        raise GazedriveError(
            f"{data_file}: schema metadata 'gazedrive' must be a JSON object, "
            f"got {type(meta).__name__}"
        )
    index = meta.get(constants.EPISODE_INDEX)
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise GazedriveError(
            f"{data_file}: metadata {constants.EPISODE_INDEX!r} is {index!r}; expected a whole number ≥ 0"
        )
    if data_file.stem.startswith("ep_") and data_file.stem != episode_name(index):
        raise GazedriveError(
            f"{data_file}: metadata {constants.EPISODE_INDEX!r} is {index}; expected the file's own "
            f"episode ({data_file.stem})"
        )
    return meta
