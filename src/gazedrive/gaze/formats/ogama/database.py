"""Read one subject's trials from an OGAMA project database (SQLite) into raw trials.

What the database holds and how it is checked is in :mod:`gazedrive.gaze.formats.ogama`; this module
only reads, and names the table, row and column of anything malformed.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.ogama.numbers import numbers, parse_numbers
from gazedrive.gaze.formats.ogama.recording import OgamaRecording, check_order
from gazedrive.gaze.formats.screen import choose_subject, names_text, one_line


@dataclass
class _DatabaseRows:
    """What a project database holds for one subject: raw rows of each table."""

    subject: str
    table: str  # the subject's raw-data table
    raw: list[tuple]  # ID, TrialSequence, Time, PupilDiaX, PupilDiaY, GazePosX, GazePosY
    trials: list[tuple]  # ID, TrialSequence, TrialID, TrialName, TrialStartTime
    events: list[tuple]  # ID, TrialSequence, EventTime, EventType, EventTask, EventParam


def _query_database(con: sqlite3.Connection, path: Path, subject: str) -> _DatabaseRows:
    tables = {
        n.lower(): n for (n,) in con.execute("select name from sqlite_master where type='table'")
    }
    for required in ("Subjects", "Trials", "TrialEvents"):
        if required.lower() not in tables:
            raise GazedriveError(f"{path}: not an OGAMA project database (no table {required})")
    subjects = [_text(s) for (s,) in con.execute("select SubjectName from Subjects order by ID")]
    if not subjects:  # OGAMA's empty template, or a project nobody was recorded into yet
        raise GazedriveError(
            f"{path}: the database holds no recordings (table Subjects is empty); expected an "
            "OGAMA project with at least one recorded or imported subject"
        )
    subject = choose_subject(subject, subjects, str(path))
    table = tables.get(f"{subject}rawdata".lower())
    if table is None:
        have = sorted(
            n for n in tables.values() if n.lower().endswith("rawdata") and n != "Rawdata"
        )
        raise GazedriveError(
            f"{path}: table '{one_line(subject)}Rawdata' does not exist "
            f"(subject tables: {names_text(have)})"
        )
    quoted = '"' + table.replace('"', '""') + '"'
    raw = con.execute(
        f"select ID, TrialSequence, Time, PupilDiaX, PupilDiaY, GazePosX, GazePosY "
        f"from {quoted} where SubjectName = ? order by ID",
        (subject,),
    ).fetchall()
    trials = con.execute(
        "select ID, TrialSequence, TrialID, TrialName, TrialStartTime from Trials "
        "where SubjectName = ?",
        (subject,),
    ).fetchall()
    events = con.execute(
        "select ID, TrialSequence, EventTime, EventType, EventTask, EventParam "
        "from TrialEvents where SubjectName = ? order by ID",
        (subject,),
    ).fetchall()
    return _DatabaseRows(subject, table, raw, trials, events)


def _read_database_rows(path: Path, subject: str) -> _DatabaseRows:
    try:
        con = sqlite3.connect(path.resolve().as_uri() + "?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise GazedriveError(f"{path}: cannot open the database ({exc})") from exc
    try:
        return _query_database(con, path, subject)
    except sqlite3.DatabaseError as exc:
        raise GazedriveError(f"{path}: cannot read it as an OGAMA database ({exc})") from exc
    finally:
        con.close()


def _database_samples(db: _DatabaseRows, where: str) -> tuple[dict[str, np.ndarray], list[str]]:
    """The raw table's numbers per column, and each row's label."""
    cols = list(zip(*db.raw, strict=True))
    labels = [f"row ID {i}" for i in cols[0]]
    names = ("TrialSequence", "Time", "PupilDiaX", "PupilDiaY", "GazePosX", "GazePosY")
    v = {n: numbers(cols[k + 1], n, labels, where) for k, n in enumerate(names)}
    for name, what in (("TrialSequence", "empty TrialSequence"), ("Time", "sample without a Time")):
        empty = np.flatnonzero(np.isnan(v[name]))
        if len(empty):
            raise GazedriveError(f"{where}, {labels[empty[0]]}: {what}")
    return v, labels


def _database_events(rows: list[tuple], path: Path) -> pd.DataFrame:
    """TrialEvents rows → trial, time_ms, type, task, param, label."""
    ev = pd.DataFrame(rows, columns=["id", "trial", "time_ms", "type", "task", "param"])
    for column in ("type", "task", "param"):  # SQLite may hand back NULLs, numbers, blobs
        ev[column] = ev[column].map(_text).astype(object)
    ev_labels = [f"TrialEvents row ID {i}" for i in ev["id"]]
    ev["time_ms"] = numbers(ev["time_ms"].to_list(), "EventTime", ev_labels, str(path))
    ev["label"] = ev_labels
    return ev


def read_database(path: Path, subject: str = "") -> list[OgamaRecording]:
    """Read one subject's trials from an OGAMA project database (SQLite)."""
    db = _read_database_rows(path, subject)
    subject, where = db.subject, f"{path}, table {one_line(db.table)}"
    if not db.raw:
        raise GazedriveError(f"{where}: no samples for subject {subject!r}")
    v, labels = _database_samples(db, where)
    trial_info = _trials(db.trials, path)
    ev = _database_events(db.events, path)
    recordings = []
    for trial in pd.unique(v["TrialSequence"]):
        mask = v["TrialSequence"] == trial
        idx = np.flatnonzero(mask)
        check_order(v["Time"][idx], [labels[i] for i in idx], where)
        tid, name, start_ms = trial_info.get(int(trial), (None, "", np.nan))
        part = ev[ev["trial"] == trial]
        recordings.append(
            OgamaRecording(
                subject=subject,
                trial_sequence=int(trial),
                start_ms=start_ms,
                time_ms=v["Time"][idx],
                gaze=np.stack([v["GazePosX"][idx], v["GazePosY"][idx]], 1),
                pupil=np.stack([v["PupilDiaX"][idx], v["PupilDiaY"][idx]], 1),
                events=part[["time_ms", "type", "task", "param", "label"]].reset_index(drop=True),
                where=f"{path} (subject {subject!r}, trial {int(trial)})",
                trial_id=tid,
                trial_name=name,
            )
        )
    return recordings


def _text(value: Any) -> str:
    """A database value as text: NULL → "", a blob decoded leniently."""
    if value is None:
        return ""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    return str(value)


def _trials(rows: list[tuple], path: Path) -> dict[int, tuple[int | None, str, float]]:
    """Trials table rows → TrialSequence: (TrialID, TrialName, TrialStartTime in ms)."""
    if not rows:
        return {}
    ids, seqs, tids, names, starts = zip(*rows, strict=True)
    labels = [f"row ID {i}" for i in ids]
    num = parse_numbers(
        {"TrialSequence": seqs, "TrialStartTime": starts}, labels, f"{path}, table Trials"
    )
    return {
        int(seq): (
            tid if isinstance(tid, int) and not isinstance(tid, bool) else None,
            _text(name),
            start,
        )
        for seq, tid, name, start in zip(
            num["TrialSequence"], tids, names, num["TrialStartTime"], strict=True
        )
        if not np.isnan(seq)
    }
