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

from gazedrive import constants
from gazedrive.config import ResumeRule, check_resume
from gazedrive.data.folders import episode_name
from gazedrive.data.read_errors import PARQUET_JSON_ERRORS, reason
from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_path

# Column names of the stream file (kept here: only the gaze stage reads them).
T_COL, X_COL, Y_COL, VALID_COL = "t", "x", "y", "valid"
SOURCES = ("synthetic", "ogama-text", "ogama-db", "tobii", "tobii-prolab", "eyelink", "mouse")
# Bounds that keep garbage out while allowing any real recording: |time| up to ~3000 years
# of seconds (float64 still resolves 10 µs there), gaze up to a million px off the frame.
MAX_TIME_S = 1e11
MAX_PIXELS = 1e6
MAX_RATE_HZ = 1e5
META_NAME = constants.PARQUET_META_KEY.decode()  # the schema metadata key, for messages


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
        # A sample without a position (NaN) is not a gaze point, whatever its flag says. An
        # infinite or huge one stays valid (inf in float32) so that check() refuses it
        # instead of letting garbage pass as a blink.
        with np.errstate(over="ignore"):
            x = np.asarray(self.x, dtype=np.float64).astype(np.float32)
            y = np.asarray(self.y, dtype=np.float64).astype(np.float32)
        self.valid = self.valid & ~np.isnan(x) & ~np.isnan(y)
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
        if np.abs(self.t).max() > MAX_TIME_S:
            raise GazedriveError(
                f"{where}: sample time {self.t[np.argmax(np.abs(self.t))]:g} s is outside "
                f"±{MAX_TIME_S:g} s; expected seconds on the tracker clock"
            )
        far = self.valid & ~((np.abs(self.x) <= MAX_PIXELS) & (np.abs(self.y) <= MAX_PIXELS))
        if far.any():
            i = int(np.argmax(far))
            raise GazedriveError(
                f"{where}: sample {i} lies at ({self.x[i]:g}, {self.y[i]:g}), outside "
                f"±{MAX_PIXELS:g} frame pixels; expected frame pixels"
            )
        back = np.flatnonzero(np.diff(self.t) < 0)
        if len(back):
            i = int(back[0]) + 1
            raise GazedriveError(
                f"{where}: sample times go backwards at sample {i} "
                f"({self.t[i - 1]:.6f} s then {self.t[i]:.6f} s)"
            )
        if self.source not in SOURCES:
            raise GazedriveError(f"{where}: source {self.source!r} is not one of {SOURCES}")
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= MAX_RATE_HZ):
            raise GazedriveError(
                f"{where}: rate_hz must be a positive number up to {MAX_RATE_HZ:g}, "
                f"got {self.rate_hz}"
            )
        for name, value in self.markers.items():
            if not (math.isfinite(value) and abs(value) <= MAX_TIME_S):
                raise GazedriveError(
                    f"{where}: marker {name!r} has no finite time within ±{MAX_TIME_S:g} s"
                )

    def metadata(self) -> dict[str, Any]:
        return {
            **self.extra,
            "source": self.source,
            "rate_hz": float(self.rate_hz),
            "markers": dict(self.markers),
        }


def stream_path(root: str | Path, episode: int) -> Path:
    return Path(root) / constants.GAZE_DIR / f"{episode_name(episode)}.parquet"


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
    table = table.replace_schema_metadata(
        {constants.PARQUET_META_KEY: json.dumps(stream.metadata())}
    )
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
        names = table.column_names  # decodes every name: a damaged one is refused here
        raw = (table.schema.metadata or {}).get(constants.PARQUET_META_KEY)
        if raw is None:
            raise GazedriveError(
                f"{path}: not a readable gazedrive gaze stream (no {META_NAME!r} metadata)"
            )
        meta = json.loads(raw)
    except PARQUET_JSON_ERRORS as exc:
        raise GazedriveError(
            f"{path}: not a readable gazedrive gaze stream ({reason(exc)})"
        ) from exc
    if not isinstance(meta, dict):
        raise GazedriveError(f"{path}: metadata {META_NAME!r} is not a JSON object")
    missing = [c for c in (T_COL, X_COL, Y_COL, VALID_COL) if c not in names]
    if missing:
        raise GazedriveError(f"{path}: missing column(s) {', '.join(missing)}")
    extra = {k: v for k, v in meta.items() if k not in ("source", "rate_hz", "markers")}
    stream = GazeStream(
        t=_numbers(table, T_COL, path),
        x=_numbers(table, X_COL, path),
        y=_numbers(table, Y_COL, path),
        valid=_flags(table, path),
        source=str(meta.get("source", "")),
        rate_hz=_number(meta.get("rate_hz"), "rate_hz", path),
        markers=_markers(meta.get("markers", {}), path),
        extra=extra,
    )
    stream.check(str(path))
    return stream


def _column(table: pa.Table, name: str, path: Path) -> pa.ChunkedArray:
    if len(table.schema.get_all_field_indices(name)) != 1:
        raise GazedriveError(f"{path}: column {name!r} appears more than once")
    return table[name]


def _numbers(table: pa.Table, name: str, path: Path) -> np.ndarray:
    """A numeric column as float64, nulls → NaN; any other type is refused."""
    column = _column(table, name, path)
    if not (pa.types.is_integer(column.type) or pa.types.is_floating(column.type)):
        raise GazedriveError(f"{path}: column {name!r} is {column.type}; expected numbers")
    # Unsafe cast: an int beyond 2**53 becomes the nearest float, and check() judges it.
    return column.cast(pa.float64(), safe=False).fill_null(np.nan).to_numpy()


def _flags(table: pa.Table, path: Path) -> np.ndarray:
    """The valid column as bool; a null (or 0) flag is not valid."""
    column = _column(table, VALID_COL, path)
    if not (pa.types.is_boolean(column.type) or pa.types.is_integer(column.type)):
        raise GazedriveError(f"{path}: column 'valid' is {column.type}; expected booleans")
    return column.cast(pa.bool_()).fill_null(False).to_numpy(zero_copy_only=False)


def _shown(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _number(value: Any, name: str, path: Path) -> float:
    """A metadata number; JSON's unbounded integers beyond float range are refused too."""
    if not isinstance(value, bool) and isinstance(value, int | float):
        try:
            return float(value)
        except OverflowError:
            pass
    raise GazedriveError(f"{path}: metadata {name!r} is {_shown(value)}; expected a number")


def _markers(value: Any, path: Path) -> dict[str, float]:
    if not isinstance(value, dict):
        raise GazedriveError(f"{path}: metadata 'markers' is {_shown(value)}; expected name → time")
    return {str(k): _number(v, f"markers.{k}", path) for k, v in value.items()}


def stream_episodes(root: str | Path) -> list[int]:
    """Episode indices that have a gaze stream, sorted."""
    return sorted(int(p.stem[3:]) for p in (Path(root) / constants.GAZE_DIR).glob("ep_*.parquet"))


def refuse_existing(root: str | Path, episodes: list[int], overwrite: bool) -> None:
    """Stop before writing anything if a stream would be replaced without ``overwrite``."""
    if overwrite:
        return
    taken = [i for i in episodes if stream_path(root, i).exists()]
    if taken:
        raise GazedriveError(
            f"{Path(root) / constants.GAZE_DIR}: gaze streams already exist for episode(s) "
            f"{', '.join(map(str, taken))}; pass --overwrite to replace them"
        )


def refuse_mixed_sources(root: str | Path, episodes: list[int], config: Any) -> None:
    """Stop before writing if ``gaze/config.json`` would describe only some streams: other
    episodes hold streams of another source or settings than ``config`` (a StageConfig),
    and the file keeps one config for all (the perfect-gaze bound rebuilds gaze from it)."""
    path = Path(root) / constants.GAZE_DIR / "config.json"
    others = [i for i in stream_episodes(root) if i not in set(episodes)]
    if not others or not path.is_file():
        return
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):  # unreadable: it describes no stream
        saved = None
    now = {"config": type(config).__name__, **config.to_dict()}
    shown = ", ".join(map(str, others[:5])) + (", ..." if len(others) > 5 else "")
    # Not a resume of one run but the same question: may these settings join the folder's?
    # Exactly its config, every key (the file must describe every stream it covers).
    rule = ResumeRule(
        "gaze",
        missing="differs",
        option_names={"config": "source"},
        refusal=f"episode(s) {shown} hold gaze of another source or settings",
        hint=f"writing episode(s) {', '.join(map(str, episodes))} with these would mix them "
        "under one config; use the same source and settings, or write every episode with "
        "--overwrite",
    )
    check_resume(path, saved if isinstance(saved, dict) else {}, now, rule)
