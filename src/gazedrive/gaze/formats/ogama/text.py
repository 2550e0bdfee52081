"""Read an OGAMA text export (tab- or ';'-separated) into raw trials, one per subject and trial.

What the format holds and how it is checked is in :mod:`gazedrive.gaze.formats.ogama`; this module
only parses, and names the line and the column of anything malformed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.ogama.numbers import FIELDS, parse_numbers
from gazedrive.gaze.formats.ogama.recording import OgamaRecording, check_order
from gazedrive.gaze.formats.screen import read_text as decode_file

TEXT_REQUIRED = (
    "SubjectName",
    "TrialSequence",
    "TrialStartTime",
    "EventTime",
    "EventType",
    "EventTask",
    "EventParam",
    "Time",
    "PupilDiaX",
    "PupilDiaY",
    "GazePosX",
    "GazePosY",
)


def _text_columns(path: Path) -> tuple[dict[str, list[str]], list[str]]:
    """The export's TEXT_REQUIRED columns as text cells per row, and each row's label."""
    lines = [
        (n, line)
        for n, line in enumerate(decode_file(path).splitlines(), 1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise GazedriveError(f"{path}: empty file (no header row after the # comment lines)")
    header_no, header = lines[0]
    sep = "\t" if "\t" in header else ";" if ";" in header else None
    if sep is None:
        raise GazedriveError(f"{path}, line {header_no}: header is neither tab- nor ';'-separated")
    names = [c.strip() for c in header.split(sep)]
    while names and names[-1] == "":
        names.pop()  # OGAMA ends the header with a separator
    missing = [c for c in TEXT_REQUIRED if c not in names]
    if missing:
        raise GazedriveError(f"{path}, line {header_no}: missing column(s) {', '.join(missing)}")
    rows = [line.split(sep) for _, line in lines[1:]]
    numbers_of_lines = [n for n, _ in lines[1:]]
    need = max(names.index(c) for c in TEXT_REQUIRED) + 1
    for n, fields in zip(numbers_of_lines, rows, strict=True):
        if len(fields) < need or (
            len(fields) > len(names) and any(f.strip() for f in fields[len(names) :])
        ):
            raise GazedriveError(
                f"{path}, line {n}: {len(fields)} fields, the header has {len(names)}"
            )
    if not rows:
        raise GazedriveError(f"{path}: header only, no samples")
    index = {c: names.index(c) for c in TEXT_REQUIRED}
    col = {c: [r[i] if i < len(r) else "" for r in rows] for c, i in index.items()}
    return col, [f"line {n}" for n in numbers_of_lines]


def _text_frame(col: dict[str, list[str]], labels: list[str], where: str) -> pd.DataFrame:
    """One row per line: numbers parsed, each row a gaze sample, an event or both."""
    event = np.array([v.strip() != "" for v in col["EventType"]])
    gaze_given = np.array(
        [
            (a.strip() + b.strip()) != ""
            for a, b in zip(col["GazePosX"], col["GazePosY"], strict=True)
        ]
    )
    num = parse_numbers({c: col[c] for c in FIELDS}, labels, where)
    time = num["Time"]
    sample = gaze_given | (~event & ~np.isnan(time))
    stray = np.flatnonzero(~sample & ~event)
    if len(stray):
        raise GazedriveError(
            f"{where}, {labels[stray[0]]}: row is neither a gaze sample nor an event"
        )
    no_time = np.flatnonzero(sample & np.isnan(time))
    if len(no_time):
        raise GazedriveError(f"{where}, {labels[no_time[0]]}: gaze sample without a Time")
    frame = pd.DataFrame(
        {
            "subject": [s.strip() for s in col["SubjectName"]],
            "trial": num["TrialSequence"],
            "start": num["TrialStartTime"],
            "time": time,
            "sample": sample,
            "event": event,
            "label": labels,
            "gx": num["GazePosX"],
            "gy": num["GazePosY"],
            "px": num["PupilDiaX"],
            "py": num["PupilDiaY"],
            "etime": np.where(event, num["EventTime"], np.nan),
            "etype": [s.strip() for s in col["EventType"]],
            "etask": [s.strip() for s in col["EventTask"]],
            "eparam": [s.strip() for s in col["EventParam"]],
        }
    )
    no_trial = np.flatnonzero(frame["trial"].isna().to_numpy())
    if len(no_trial):
        raise GazedriveError(f"{where}, {labels[no_trial[0]]}: empty TrialSequence")
    return frame


def read_text(path: Path) -> list[OgamaRecording]:
    """Parse an OGAMA text export into recordings (one per subject and trial)."""
    where = str(path)
    col, labels = _text_columns(path)
    frame = _text_frame(col, labels, where)
    recordings = []
    for (subject, trial), part in frame.groupby(["subject", "trial"], sort=False):
        samples, events = part[part["sample"]], part[part["event"]]
        starts = part["start"].dropna()
        events = events.rename(
            columns={"etime": "time_ms", "etype": "type", "etask": "task", "eparam": "param"}
        )[["time_ms", "type", "task", "param", "label"]]
        recordings.append(
            OgamaRecording(
                subject=subject,
                trial_sequence=int(trial),
                start_ms=float(starts.iloc[0]) if len(starts) else float("nan"),
                time_ms=samples["time"].to_numpy(),
                gaze=samples[["gx", "gy"]].to_numpy(),
                pupil=samples[["px", "py"]].to_numpy(),
                events=events.reset_index(drop=True),
                where=f"{where} (subject {subject!r}, trial {int(trial)})",
            )
        )
        check_order(samples["time"].to_numpy(), samples["label"].to_list(), where)
    return recordings
