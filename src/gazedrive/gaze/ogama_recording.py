"""OGAMA recordings as read: the trial record, the subject chosen, names and order in messages.

What both readers (the text export, gazedrive.gaze.ogama_text; the project database,
gazedrive.gaze.ogama_db) hand on, and the checks they share.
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


def one_line(name: str) -> str:
    """A name from the file as messages show it: as is, or escaped if it would break a line."""
    return name if name.isprintable() else repr(name)[1:-1]


def names_text(names: list[str]) -> str:
    # An empty name ('' from a blank cell) shown as '', not as nothing between two commas.
    return ", ".join(one_line(n) if n else "''" for n in names) or "none"


def choose_subject(
    subject: str, subjects: list[str], where: str, what: str = "subject", flag: str = "--subject"
) -> str:
    """The subject asked for (any case), else the only one; ``what`` and ``flag`` name them as
    the importer's option does (Pro Lab: participant, --participant)."""
    if not subjects:
        raise GazedriveError(f"{where}: no {what}s in it, so nothing to import")
    if subject:
        match = [s for s in subjects if s.lower() == subject.lower()]
        if not match:
            raise GazedriveError(
                f"{where}: no {what} {subject!r} ({what}s: {names_text(subjects)})"
            )
        return match[0]
    if len(set(subjects)) != 1:
        raise GazedriveError(
            f"{where}: {len(set(subjects))} {what}s ({names_text(subjects)}); "
            f"choose one with {flag}"
        )
    return subjects[0]
