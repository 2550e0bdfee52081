"""One OGAMA trial as read, what both readers (the text export, :mod:`.text`; the project
database, :mod:`.database`) hand on, and the time-order check they share.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from gazedrive.errors import GazedriveError


@dataclass
class OgamaRecording:
    """One trial of one subject, as OGAMA stored it (times in ms, positions in screen px)."""

    subject: str
    trial_sequence: int
    start_ms: float  # TrialStartTime (NaN if unknown)
    time_ms: np.ndarray
    gaze: np.ndarray  # (N, 2), NaN where the field was empty
    pupil: np.ndarray  # (N, 2)
    events: pd.DataFrame  # time_ms (as stored), type, task, param
    where: str  # file / table, for messages
    trial_id: int | None = None
    trial_name: str = ""


def check_order(time_ms: np.ndarray, labels: list[str], where: str) -> None:
    back = np.flatnonzero(np.diff(time_ms) < 0)
    if len(back):
        i = int(back[0]) + 1
        raise GazedriveError(
            f"{where}, {labels[i]}: Time goes backwards "
            f"({time_ms[i - 1]:g} ms then {time_ms[i]:g} ms)"
        )
