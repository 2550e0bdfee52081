"""One recorder for every drive, so oracle episodes (``collect``) and human ones (``drive
--human``) have the same per-frame columns, dtypes and metadata.

Per frame, before the step: the frame, the sim time, the label action, the executed action,
the car pose, the oracle's look-ahead target, the camera zoom and any extra columns; the
step's reward is added after it. See docs/FORMAT.md for the columns.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from gazedrive import constants
from gazedrive.data.episode import Episode
from gazedrive.sim.base import CarState


class EpisodeRecorder:
    def __init__(self, extra_columns: Sequence[str] = ()) -> None:
        self.extra_columns = tuple(extra_columns)
        self.frames: list[np.ndarray] = []
        self.rows: list[tuple] = []
        self.total_reward = 0.0

    def record(
        self,
        frame: np.ndarray,
        sim_time: float,
        label: Sequence[float],
        executed: Sequence[float],
        car: CarState,
        target: Sequence[float],
        zoom: float,
        extra: Sequence[float] = (),
    ) -> None:
        """The frame the driver saw and what it did; call :meth:`reward` after the step."""
        self.frames.append(frame)
        pose = (car.x, car.y, car.heading, car.speed)
        self.rows.append(
            (len(self.rows), sim_time, *label, *executed, *pose, *target, zoom, *extra)
        )

    def reward(self, reward: float) -> None:
        self.rows[-1] = (*self.rows[-1], reward)
        self.total_reward += reward

    def columns(self) -> list[str]:
        return [
            constants.FRAME_INDEX,
            constants.TIMESTAMP,
            *constants.ACTION_COLUMNS,
            *constants.EXECUTED_COLUMNS,
            *constants.POSE_COLUMNS,
            *constants.TARGET_COLUMNS,
            constants.ZOOM,
            *self.extra_columns,
            constants.REWARD,
        ]

    def table(self) -> pd.DataFrame:
        columns = self.columns()
        table = pd.DataFrame(self.rows, columns=columns)
        table[constants.FRAME_INDEX] = table[constants.FRAME_INDEX].astype(np.int32)
        for c in columns[1:]:
            table[c] = table[c].astype(np.float64 if c == constants.TIMESTAMP else np.float32)
        return table

    def episode(
        self,
        track: np.ndarray,
        seed: int,
        lap_finished: bool,
        tiles_visited: int,
        camera: str,
        fps: float,
        **meta: Any,
    ) -> Episode:
        """The finished episode; ``meta`` adds to the common metadata."""
        table = self.table()
        times = table[constants.TIMESTAMP].to_numpy()
        common = {
            "seed": int(seed),
            "return": float(self.total_reward),
            "lap_finished": bool(lap_finished),
            "tiles_visited": tiles_visited,
            "track_tiles": len(track),
            "lap_fraction": tiles_visited / len(track),
            "camera": camera,
            "fps": fps,
            # A real session's operator presses a key as the drive starts and ends; both the
            # simulator log and the gaze recorder log it, which is what the sync stage aligns.
            "sync_markers": {"start": float(times[0]), "end": float(times[-1])},
        }
        return Episode(np.stack(self.frames).astype(np.uint8), table, track, {**common, **meta})
