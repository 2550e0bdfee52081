"""What an episode's stored arrays must hold: the data table's columns, the frames, the track."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from gazedrive import constants
from gazedrive.errors import GazedriveError

# Valid range of each label column (CarRacing's action space) and how far a stored value may
# stray outside it (float32 rounding, a clipped sum) before the file is refused.
ACTION_RANGES = {"steer": (-1.0, 1.0), "gas": (0.0, 1.0), "brake": (0.0, 1.0)}
ACTION_TOLERANCE = 1e-3


def check_table(path: Path, table: pa.Table) -> None:
    """Refuse (one line naming the file and column) what a data file must not hold: missing
    or non-numeric label/time columns, NaN or infinite values, actions outside their ranges
    (beyond ACTION_TOLERANCE), decreasing timestamps, and a speed column (where there is one)
    that is not floats, not finite or negative."""
    names = table.column_names
    missing = [c for c in (constants.TIMESTAMP, *constants.ACTION_COLUMNS) if c not in names]
    if missing:
        raise GazedriveError(f"{path}: missing column(s) {', '.join(missing)}")
    for name in (constants.TIMESTAMP, *constants.ACTION_COLUMNS):
        if names.count(name) > 1:
            raise GazedriveError(f"{path}: column {name!r} appears more than once")
        column = table.column(name)
        kind = column.type
        if not (pa.types.is_floating(kind) or pa.types.is_integer(kind)):
            raise GazedriveError(f"{path}: column {name!r} is {kind}; expected numbers")
        if column.null_count:
            raise GazedriveError(f"{path}: column {name!r} has {column.null_count} null value(s)")
        values = column.to_numpy().astype(np.float64)
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.argmax(bad))
            raise GazedriveError(
                f"{path}: column {name!r} row {row} is {values[row]}; expected a finite number"
            )
        if name == constants.TIMESTAMP:
            steps = np.diff(values)
            if (steps < 0).any():
                row = int(np.argmax(steps < 0)) + 1
                raise GazedriveError(
                    f"{path}: column {name!r} decreases at row {row} ({values[row - 1]} → "
                    f"{values[row]}); expected non-decreasing simulator times"
                )
            continue
        low, high = ACTION_RANGES[name]
        out = (values < low - ACTION_TOLERANCE) | (values > high + ACTION_TOLERANCE)
        if out.any():
            row = int(np.argmax(out))
            raise GazedriveError(
                f"{path}: column {name!r} row {row} is {values[row]:.6g}; expected a value in "
                f"[{low:g}, {high:g}]"
            )
    if constants.SPEED in names:  # the drivers' speed input: the car's measured speed
        column = table.column(constants.SPEED)
        kind = column.type
        if not pa.types.is_floating(kind):
            raise GazedriveError(
                f"{path}: column {constants.SPEED!r} is {kind}; expected float32 (world units/s)"
            )
        speed = column.to_numpy(zero_copy_only=False).astype(np.float64)
        bad = ~(np.isfinite(speed) & (speed >= 0))
        if bad.any():
            row = int(np.argmax(bad))
            raise GazedriveError(
                f"{path}: column {constants.SPEED!r} row {row} is {speed[row]}; expected a "
                "finite speed ≥ 0"
            )


def check_frames(path: Path, frames: Any, frame_shape: tuple[int, int, int]) -> None:
    """Frames must be uint8 (T, H, W, 3), and (H, W, 3) must be info.json's frame_shape."""
    if not isinstance(frames, np.ndarray) or frames.dtype != np.uint8 or frames.ndim != 4:
        got = f"{frames.dtype} {frames.shape}" if isinstance(frames, np.ndarray) else type(frames)
        raise GazedriveError(f"{path}: array 'frames' is {got}; expected uint8 (T, H, W, 3)")
    if frames.shape[1:] != tuple(frame_shape):
        raise GazedriveError(
            f"{path}: array 'frames' has frames of {frames.shape[1:]}; expected "
            f"{tuple(frame_shape)} (meta/info.json frame_shape)"
        )


def check_track(path: Path, track: Any) -> None:
    """The centre line: finite floats (N, 4)."""
    ok = (
        isinstance(track, np.ndarray)
        and track.ndim == 2
        and track.shape[1] == 4
        and np.issubdtype(track.dtype, np.floating)
    )
    if not ok:
        got = f"{track.dtype} {track.shape}" if isinstance(track, np.ndarray) else type(track)
        raise GazedriveError(f"{path}: array 'track' is {got}; expected float64 (N, 4)")
    if not np.isfinite(track).all():
        raise GazedriveError(f"{path}: array 'track' holds NaN or infinite values")
