"""Property test of the OGAMA project-database reader: a real template database with hostile
values written into any column (NULLs, blobs, text, huge or infinite numbers), rows deleted
or tables dropped, reads as valid recordings or stops with a GazedriveError.

A few hundred examples by default; 10,000 with ``pytest -m slow tests/gaze/formats/test_ogama_database_properties.py``.
"""

from __future__ import annotations

import contextlib
import shutil
import sqlite3
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fixtures.ogama import check_file, trial_data, write_db

FAST = settings(
    max_examples=200,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
SLOW = settings(FAST, max_examples=10_000)
COLUMNS = {
    "Subjects": ["SubjectName"],
    "Trials": ["SubjectName", "TrialID", "TrialName", "TrialSequence", "TrialStartTime"],
    "TrialEvents": ["SubjectName", "TrialSequence", "EventTime", "EventType", "EventTask",
                    "EventParam"],
    "P01Rawdata": ["SubjectName", "TrialSequence", "Time", "PupilDiaX", "PupilDiaY",
                   "GazePosX", "GazePosY"],
}  # fmt: skip
VALUES = st.one_of(
    st.sampled_from([None, "", "P01", "Key: F5", "1,5", "1.234,5", "1,121.2315", "nan", "inf"]),
    st.sampled_from([b"\x00\xff", 2**63 - 1, -(2**63), 1e308, float("inf"), -1, 0, 1.5, True]),
    st.integers(-(10**15), 10**15),
    st.floats(),
    st.text(max_size=6),
)
EDIT = st.tuples(
    st.sampled_from(sorted(COLUMNS)),
    st.integers(0, 6),  # column (mod the table's)
    VALUES,
    st.integers(1, 400),  # rows changed (the lowest IDs)
    st.sampled_from(["update"] * 18 + ["delete", "drop"]),
)


@pytest.fixture(scope="module")
def workdir():
    with tempfile.TemporaryDirectory() as folder:
        base = write_db(Path(folder) / "base.db", [trial_data(1, 1.0), trial_data(2, 1.0)])
        yield Path(folder), base


def _database_property(workdir, edits, subject: str) -> None:
    folder, base = workdir
    path = folder / "project.db"
    shutil.copyfile(base, path)
    con = sqlite3.connect(path)
    for table, column, value, rows, action in edits:
        name = COLUMNS[table][column % len(COLUMNS[table])]
        sql = {
            "drop": (f"drop table if exists {table}", ()),
            "delete": (f"delete from {table} where ID <= ?", (rows,)),
            "update": (f"update {table} set {name} = ? where ID <= ?", (value, rows)),
        }[action]
        # A NOT NULL column, or a table dropped before: the edit is skipped.
        with contextlib.suppress(sqlite3.Error):
            con.execute(*sql)
    con.commit()
    con.close()
    check_file(path, subject)


@FAST
@given(st.lists(EDIT, max_size=3), st.sampled_from(["", "", "p01", "P02"]))
def test_any_damaged_database_reads_as_valid_data_or_a_gazedrive_error(workdir, edits, subject):
    _database_property(workdir, edits, subject)


@pytest.mark.slow
@SLOW
@given(st.lists(EDIT, max_size=3), st.sampled_from(["", "", "p01", "P02"]))
def test_any_damaged_database_reads_as_valid_data_or_a_gazedrive_error_10k(workdir, edits, subject):
    _database_property(workdir, edits, subject)
