"""Property tests of the OGAMA text reader: hostile input parses to valid data or stops with
a GazedriveError, never another exception; N4/N2 numbers in en-US and de-DE round-trip.

The default run draws a few hundred examples per property; the ``slow`` variants draw
10,000 (``pytest -m slow tests/gaze/formats/test_ogama_text_properties.py``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fixtures.ogama import COLUMNS, check_file
from fixtures.properties import check_damaged
from gazedrive.gaze.formats.ogama import read_recordings
from gazedrive.gaze.formats.ogama.numbers import MAX_PX
from gazedrive.gaze.formats.screen import SQLITE_MAGIC

FAST = settings(
    max_examples=200,
    deadline=None,
    database=None,  # nothing written into the work tree
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
SLOW = settings(FAST, max_examples=10_000)
HOSTILE = [
    "inf", "-inf", "Infinity", "∞", "nan", "NaN", "n. def.", "1e30", "-1e30", "1e20",
    "1e400", "1e-400", "", " ", "1,2,3", "1.2.3", "1,2.3,4", "--1", "+-1", "0x10", "1_000",
    "١٢٣", "１２３", "1e", "e5", ".", ",", "+", "-", "1 234", "1\u00a0234", "1'234",
    "12,34,567", "1.234.567,8", "1,234,567.8", "0,5", "0.5", "1,000", "1.000", "2147483648",
    "-1", "1.5", "9" * 400,
]  # fmt: skip


def fmt(value: float, culture: str, decimals: int, grouped: bool = True) -> str:
    """A number as .NET's N<decimals> (grouped) or F<decimals> writes it in ``culture``."""
    text = f"{value:,.{decimals}f}" if grouped else f"{value:.{decimals}f}"
    if culture == "de-DE":
        text = text.replace(",", "\0").replace(".", ",").replace("\0", ".")
    return text


def field_text(sep: str) -> st.SearchStrategy[str]:
    """Short arbitrary text that cannot split a line or a field."""
    return st.text(max_size=8).map(lambda t: "".join(c for c in t if c != sep and c.isprintable()))


ROW = st.tuples(
    st.sampled_from(["P01"] * 19 + ["P02"]),  # SubjectName: now and then a second one
    st.sampled_from(["1"] * 9 + ["2", "0"]),  # TrialSequence
    st.sampled_from([16, 17, 16, 17, 0, 33, 100] * 3 + [-5]),  # ms since the previous row
    st.floats(-500, 3000),  # GazePosX
    st.floats(-500, 2000),  # GazePosY
    st.floats(0, 8),  # pupil
    st.sampled_from([4, 2]),  # N4 or N2
    st.booleans(),  # grouped (N) or not (F)
    st.integers(0, 5),  # 0: an event row (a key press) instead of a sample
)


def _row(row: tuple, time: int, culture: str) -> dict[str, str]:
    subject, trial, _, gx, gy, pupil, decimals, grouped, kind = row
    head = {"SubjectName": subject, "TrialSequence": trial, "TrialStartTime": "500000"}
    if kind == 0:
        key = "Key: F5" if time % 2 else "Key: F6"
        return {**head, "EventTime": str(time % 5000), "EventType": "Key", "EventTask": "Down",
                "EventParam": key}  # fmt: skip
    num = {"GazePosX": gx, "GazePosY": gy, "PupilDiaX": pupil, "PupilDiaY": pupil}
    return {
        **head,
        "Time": fmt(time, culture, 0, grouped),
        **{c: fmt(v, culture, decimals, grouped) for c, v in num.items()},
    }


@st.composite
def ogama_texts(draw) -> str:
    """An OGAMA export, mostly well formed, with hostile fields, rows and headers mixed in."""
    culture = draw(st.sampled_from(["en-US", "de-DE"]))
    sep = draw(st.sampled_from(["\t", ";"]))
    columns = list(COLUMNS)
    if draw(st.integers(0, 19)) == 19:  # Hypothesis favours 0: the rare case is the top
        del columns[draw(st.integers(0, len(columns) - 1))]
    rows = draw(st.lists(ROW, min_size=draw(st.sampled_from([1] * 9 + [0])), max_size=12))
    hostile = st.one_of(st.sampled_from(HOSTILE), field_text(sep))
    edits = draw(st.lists(st.tuples(st.integers(0, 99), st.integers(0, 99), hostile), max_size=3))
    cuts = draw(st.lists(st.tuples(st.integers(0, 99), st.integers(0, 30)), max_size=1))
    cuts = cuts if draw(st.integers(0, 4)) == 4 else []  # a short or long row, now and then
    time = draw(st.integers(0, 10**9))
    table = []
    for row in rows:
        time += row[2]
        fields = _row(row, time, culture)
        table.append([fields.get(c, "") for c in columns])
    for r, c, value in edits if table else ():
        table[r % len(table)][c % len(columns)] = value
    for r, keep in cuts if table else ():
        table[r % len(table)] = table[r % len(table)][:keep]
    lines = ["# OGAMA export", sep.join(columns) + sep]
    return "\n".join(lines + [sep.join(fields) + sep for fields in table]) + "\n"


@pytest.fixture(scope="module")
def workdir():
    with tempfile.TemporaryDirectory() as folder:
        yield Path(folder)


def _text_property(workdir: Path, text: str, encoding: str) -> None:
    path = workdir / "export.txt"
    path.write_bytes(text.encode(encoding, errors="replace"))
    check_file(path)


@FAST
@given(ogama_texts(), st.sampled_from(["utf-8", "utf-8-sig", "cp1252"]))
def test_any_export_parses_to_valid_data_or_a_gazedrive_error(workdir, text, encoding):
    _text_property(workdir, text, encoding)


@pytest.mark.slow
@SLOW
@given(ogama_texts(), st.sampled_from(["utf-8", "utf-8-sig", "cp1252"]))
def test_any_export_parses_to_valid_data_or_a_gazedrive_error_10k(workdir, text, encoding):
    _text_property(workdir, text, encoding)


@st.composite
def mangled_bytes(draw) -> bytes:
    """A well-formed export, then byte-level damage; sometimes the SQLite magic in front."""
    data = bytearray(draw(ogama_texts()).encode())
    for _ in range(draw(st.integers(0, 6))):
        at = draw(st.integers(0, len(data)))
        action = draw(st.sampled_from(["insert", "delete", "replace"]))
        chunk = draw(st.binary(min_size=1, max_size=4))
        if action == "insert":
            data[at:at] = chunk
        elif action == "delete":
            del data[at : at + len(chunk)]
        else:
            data[at : at + len(chunk)] = chunk
    if draw(st.integers(0, 9)) == 0:
        data[:0] = SQLITE_MAGIC
    return bytes(data)


@FAST
@given(mangled_bytes())
def test_damaged_bytes_parse_to_valid_data_or_a_gazedrive_error(workdir, data):
    check_damaged(workdir, data, ".txt", check_file)


@pytest.mark.slow
@SLOW
@given(mangled_bytes())
def test_damaged_bytes_parse_to_valid_data_or_a_gazedrive_error_10k(workdir, data):
    check_damaged(workdir, data, ".txt", check_file)


def one_trial(gaze_x: list[str], culture: str, sep: str = "\t") -> str:
    """A minimal valid export: one trial whose GazePosX column holds ``gaze_x``."""
    lines = [sep.join(COLUMNS) + sep]
    for k, x in enumerate(gaze_x):
        row = {
            "SubjectName": "P01",
            "TrialSequence": "1",
            "Time": fmt(500_000 + 17 * k, culture, 0),  # N0: grouped, ambiguous on its own
            "GazePosX": x,
            "GazePosY": fmt(400.0, culture, 4),
            "PupilDiaX": fmt(3.25, culture, 2),
            "PupilDiaY": fmt(3.25, culture, 2),
        }
        lines.append(sep.join(row.get(c, "") for c in COLUMNS) + sep)
    return "\n".join(lines) + "\n"


def _round_trip(workdir: Path, values: list[float], culture: str, decimals: int) -> None:
    path = workdir / "round.txt"
    path.write_text(one_trial([fmt(v, culture, decimals) for v in values], culture))
    (rec,) = read_recordings(path)[0]
    expected = [float(f"{v:.{decimals}f}") for v in values]  # what N<decimals> keeps
    assert rec.gaze[:, 0].tolist() == expected
    assert rec.gaze[:, 1].tolist() == [400.0] * len(values)
    assert rec.time_ms.tolist() == [500_000 + 17 * k for k in range(len(values))]


ROUND = st.lists(st.floats(-MAX_PX, MAX_PX, allow_nan=False), min_size=1, max_size=20)


@FAST
@given(ROUND, st.sampled_from(["en-US", "de-DE"]), st.sampled_from([4, 2]))
def test_n4_and_n2_numbers_round_trip_in_both_cultures(workdir, values, culture, decimals):
    _round_trip(workdir, values, culture, decimals)


@pytest.mark.slow
@SLOW
@given(ROUND, st.sampled_from(["en-US", "de-DE"]), st.sampled_from([4, 2]))
def test_n4_and_n2_numbers_round_trip_in_both_cultures_10k(workdir, values, culture, decimals):
    _round_trip(workdir, values, culture, decimals)


@pytest.mark.parametrize("culture", ["en-US", "de-DE"])
def test_coordinates_of_1000_px_and_more_are_read_with_their_group_separators(workdir, culture):
    # The bug this guards against: 1,121.2315 and 1.121,2315 both became 1.121.2315.
    values = [1121.2315, 999.5, 25_000.0, -1234.5678]
    _round_trip(workdir, values, culture, 4)
