"""The raw gaze stream: one file per episode, the same for every gaze source.

A stream is what a tracker hands over: samples on the tracker's *own* clock (``t`` in
seconds), the gaze point in frame pixels (``x``, ``y``, continuous column/row, NaN when
invalid), a ``valid`` flag, and the times on that same clock of the sync markers (the key
presses that both the simulator log and the tracker log recorded). The synthetic model, the
OGAMA importer, the Tobii recorder and the mouse proxy all build a :class:`GazeStream` and
call :func:`write_stream`, so later stages cannot tell where a stream came from.

File: ``<root>/gaze/ep_XXXXXX.parquet`` (docs/FORMAT.md), columns ``t`` float64, ``x``,
``y`` float32, ``valid`` bool; schema metadata ``gazedrive`` holds ``source``, ``rate_hz``,
``markers`` and any source-specific fields.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gazedrive import constants as K
from gazedrive.data.store import episode_name
from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_path

# Column names of the stream file (kept here: only the gaze stage reads them).
T_COL, X_COL, Y_COL, VALID_COL = "t", "x", "y", "valid"
SOURCES = ("synthetic", "ogama-text", "ogama-db", "tobii", "mouse")


@dataclass
class GazeStream:
    """Samples on the tracker clock plus the sync markers logged on that clock."""

    t: np.ndarray  # (N,) float64 seconds, non-decreasing
    x: np.ndarray  # (N,) float32 frame pixels (column), NaN where invalid
    y: np.ndarray  # (N,) float32 frame pixels (row), NaN where invalid
    valid: np.ndarray  # (N,) bool
    source: str
    rate_hz: float
    markers: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64)
        self.valid = np.asarray(self.valid, dtype=bool)
        # A sample without a finite position is not a gaze point, whatever its flag says.
        x = np.asarray(self.x, dtype=np.float32)
        y = np.asarray(self.y, dtype=np.float32)
        self.valid = self.valid & np.isfinite(x) & np.isfinite(y)
        self.x = np.where(self.valid, x, np.float32(np.nan)).astype(np.float32)
        self.y = np.where(self.valid, y, np.float32(np.nan)).astype(np.float32)
        self.markers = {str(k): float(v) for k, v in self.markers.items()}

    def __len__(self) -> int:
        return len(self.t)

    def check(self, where: str) -> None:
        """Raise GazedriveError (naming ``where``) unless the stream is well formed."""
        n = len(self.t)
        if not (len(self.x) == len(self.y) == len(self.valid) == n):
            raise GazedriveError(f"{where}: t, x, y and valid must have the same length")
        if n == 0:
            raise GazedriveError(f"{where}: the gaze stream has no samples")
        if not np.all(np.isfinite(self.t)):
            raise GazedriveError(f"{where}: sample times must be finite numbers")
        back = np.flatnonzero(np.diff(self.t) < 0)
        if len(back):
            i = int(back[0]) + 1
            raise GazedriveError(
                f"{where}: sample times go backwards at sample {i} "
                f"({self.t[i - 1]:.6f} s then {self.t[i]:.6f} s)"
            )
        if self.source not in SOURCES:
            raise GazedriveError(f"{where}: source {self.source!r} is not one of {SOURCES}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise GazedriveError(f"{where}: rate_hz must be a positive number, got {self.rate_hz}")
        for name, value in self.markers.items():
            if not math.isfinite(value):
                raise GazedriveError(f"{where}: marker {name!r} has no finite time")

    def metadata(self) -> dict[str, Any]:
        return {
            **self.extra,
            "source": self.source,
            "rate_hz": float(self.rate_hz),
            "markers": dict(self.markers),
        }


def stream_path(root: str | Path, episode: int) -> Path:
    return Path(root) / K.GAZE_DIR / f"{episode_name(episode)}.parquet"


def write_stream(root: str | Path, episode: int, stream: GazeStream) -> Path:
    """Write one episode's stream atomically (temp file, then rename); return its path."""
    path = stream_path(root, episode)
    stream.check(str(path))
    table = pa.table(
        {
            T_COL: pa.array(stream.t, pa.float64()),
            X_COL: pa.array(stream.x, pa.float32()),
            Y_COL: pa.array(stream.y, pa.float32()),
            VALID_COL: pa.array(stream.valid, pa.bool_()),
        }
    )
    table = table.replace_schema_metadata({K.PARQUET_META_KEY: json.dumps(stream.metadata())})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_stream(root: str | Path, episode: int) -> GazeStream:
    return read_stream_file(stream_path(root, episode))


def read_stream_file(path: str | Path) -> GazeStream:
    path = Path(path)
    if not path.is_file():
        raise GazedriveError(f"{path}: no gaze stream for this episode")
    try:
        table = pq.read_table(path)
        meta = json.loads((table.schema.metadata or {})[K.PARQUET_META_KEY])
    except (pa.ArrowInvalid, OSError, KeyError, json.JSONDecodeError) as exc:
        raise GazedriveError(f"{path}: not a readable gazedrive gaze stream ({exc})") from exc
    missing = [c for c in (T_COL, X_COL, Y_COL, VALID_COL) if c not in table.column_names]
    if missing:
        raise GazedriveError(f"{path}: missing column(s) {', '.join(missing)}")
    extra = {k: v for k, v in meta.items() if k not in ("source", "rate_hz", "markers")}
    stream = GazeStream(
        t=table[T_COL].to_numpy(zero_copy_only=False),
        x=table[X_COL].to_numpy(zero_copy_only=False),
        y=table[Y_COL].to_numpy(zero_copy_only=False),
        valid=table[VALID_COL].to_numpy(zero_copy_only=False),
        source=str(meta.get("source", "")),
        rate_hz=float(meta.get("rate_hz", float("nan"))),
        markers=meta.get("markers", {}),
        extra=extra,
    )
    stream.check(str(path))
    return stream


def stream_episodes(root: str | Path) -> list[int]:
    """Episode indices that have a gaze stream, sorted."""
    return sorted(int(p.stem[3:]) for p in (Path(root) / K.GAZE_DIR).glob("ep_*.parquet"))


def refuse_existing(root: str | Path, episodes: list[int], overwrite: bool) -> None:
    """Stop before writing anything if a stream would be replaced without ``overwrite``."""
    if overwrite:
        return
    taken = [i for i in episodes if stream_path(root, i).exists()]
    if taken:
        raise GazedriveError(
            f"{Path(root) / K.GAZE_DIR}: gaze streams already exist for episode(s) "
            f"{', '.join(map(str, taken))}; pass --overwrite to replace them"
        )
