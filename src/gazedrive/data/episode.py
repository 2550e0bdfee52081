"""One recorded episode in memory, and the episode-level split (docs/FORMAT.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from gazedrive import constants

INDEX_COLUMNS = (constants.EPISODE_INDEX, "seed", "length", "return", "lap_finished", "split")


def split_for_episode(index: int) -> str:
    """Held-out test split by episode (track): every fifth episode, stable as data grows.

    Splitting by frame would leak near-identical neighbouring frames into the test set.
    """
    return constants.SPLIT_TEST if index % 5 == 4 else constants.SPLIT_TRAIN


@dataclass
class Episode:
    """One recorded drive: frames, per-frame table, track centre line and metadata."""

    frames: np.ndarray  # (T, H, W, 3) uint8, raw as rendered (HUD included)
    table: pd.DataFrame  # one row per frame, columns from gazedrive.constants
    track: np.ndarray  # (N, 4): alpha, beta, x, y of the centre line, in driving order
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def actions(self) -> np.ndarray:
        return self.table[list(constants.ACTION_COLUMNS)].to_numpy(np.float32)

    @property
    def timestamps(self) -> np.ndarray:
        return self.table[constants.TIMESTAMP].to_numpy(np.float64)
