"""Read OGAMA recordings: a text export or a project database (SQLite) → raw trials.

What the formats hold and how they are checked is in :mod:`gazedrive.gaze.ogama`; this
module only parses, and names the file, line or row and the column of anything malformed.
"""

from __future__ import annotations

import re
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gazedrive.errors import GazedriveError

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
SQLITE_MAGIC = b"SQLite format 3\x00"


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


# OGAMA writes numbers with .NET's "N4"/"N2" format in the exporting machine's culture, so
# group separators appear (1,121.2315 in en-US, 1.121,2315 in de-DE). A file is exported in
# one culture: it is decided from all its numbers together, never per value.
CULTURES = {"en-US": (",", "."), "de-DE": (".", ",")}  # culture: (group, decimal) separator
NAN_SYMBOLS = frozenset({"nan", "n. def."})  # .NET's NaN in en-US / older de-DE
MAX_MS = 1e13  # |time| in ms: 300 years; beyond that float64 loses sub-ms resolution
MAX_PX = 1e5  # |screen position| or pupil size: no screen is 100,000 px wide


@dataclass(frozen=True)
class Field:
    """What a numeric column may hold: its bounds, whether NaN means 'no value'."""

    low: float
    high: float
    expected: str
    whole: bool = False
    nan_is_missing: bool = False


_TIME = Field(-MAX_MS, MAX_MS, f"a time in ms within ±{MAX_MS:.0e}")
_PIXELS = Field(-MAX_PX, MAX_PX, f"screen pixels within ±{MAX_PX:.0f}", nan_is_missing=True)
_PUPIL = Field(-MAX_PX, MAX_PX, f"a pupil size within ±{MAX_PX:.0f}", nan_is_missing=True)
FIELDS = {
    "TrialSequence": Field(0, 2**31 - 1, "a whole trial number in 0..2147483647", whole=True),
    "TrialStartTime": _TIME,
    "Time": _TIME,
    "EventTime": _TIME,
    "PupilDiaX": _PUPIL,
    "PupilDiaY": _PUPIL,
    "GazePosX": _PIXELS,
    "GazePosY": _PIXELS,
}
EXPECTED_FORMAT = "expected a number such as 1,121.2315 (en-US) or 1.121,2315 (de-DE)"


def _grammar(group: str, decimal: str) -> re.Pattern[str]:
    """Numbers .NET writes in a culture: grouped (N format) or plain (G/R, maybe exponent).
    ASCII digits only: Python's float() would also take other scripts' digits."""
    g, d = re.escape(group), re.escape(decimal)
    grouped = rf"[0-9]{{1,3}}(?:{g}[0-9]{{3}})+(?:{d}[0-9]+)?"
    plain = rf"(?:[0-9]+(?:{d}[0-9]+)?|{d}[0-9]+)(?:[eE][+-]?[0-9]+)?"
    return re.compile(rf"[+-]?(?:{grouped}|{plain})")


GRAMMARS = {name: _grammar(*seps) for name, seps in CULTURES.items()}


def _read_all(tokens: pd.Series, culture: str) -> np.ndarray:
    """Values of text ``tokens`` in ``culture``; NaN where that culture cannot have written
    one (1e999 parses, to inf: the range check names it)."""
    out = np.full(len(tokens), np.nan)
    ok = tokens.str.fullmatch(GRAMMARS[culture].pattern).fillna(False).to_numpy(bool)
    group, decimal = CULTURES[culture]
    plain = tokens[ok].str.replace(group, "", regex=False).str.replace(decimal, ".", regex=False)
    out[ok] = plain.map(float).to_numpy(np.float64)
    return out


@dataclass
class _Column:
    """One numeric column: its text tokens and their values under each culture."""

    name: str
    tokens: np.ndarray  # object: stripped text, "" where empty or given as a number
    given: np.ndarray  # float64: values stored as numbers (databases), NaN elsewhere
    missing: np.ndarray  # bool: no value (empty, NULL, or a NaN symbol where allowed)
    reads: dict[str, np.ndarray]  # culture → float64 value, NaN if unreadable

    @property
    def text(self) -> np.ndarray:
        return (self.tokens != "") & ~self.missing

    def readable(self, culture: str) -> np.ndarray:
        return ~np.isnan(self.reads[culture])


def _column(name: str, values: Sequence[Any]) -> _Column:
    series = pd.Series(values, dtype=object)
    if pd.api.types.infer_dtype(series, skipna=False) in ("string", "empty"):  # text: fast
        tokens = series.str.strip().to_numpy(object)
        given = np.full(len(tokens), np.nan)
    else:
        tokens, given = _mixed(values)
    codes, unique = pd.factorize(pd.Series(tokens, dtype=object))
    unique = pd.Series(unique, dtype=object)  # each distinct token is parsed once
    reads = {c: _read_all(unique, c)[codes] for c in CULTURES}
    is_nan = unique.str.lower().isin(NAN_SYMBOLS).to_numpy(bool)[codes]
    missing = ((tokens == "") & np.isnan(given)) | (is_nan & FIELDS[name].nan_is_missing)
    return _Column(name, tokens, given, missing, reads)


def _mixed(values: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """Database values: text tokens, and the values SQLite stored as numbers."""
    tokens = np.empty(len(values), dtype=object)
    given = np.full(len(values), np.nan)
    for i, v in enumerate(values):
        if isinstance(v, str):
            tokens[i] = v.strip()
        elif isinstance(v, int | float) and not isinstance(v, bool):
            tokens[i], given[i] = "", float(v)
        else:  # None (SQL NULL) is empty; anything else keeps its repr to be refused
            tokens[i] = "" if v is None else repr(v)
    return tokens, given


def _first(columns: list[_Column], test) -> tuple[int, _Column] | None:
    """The earliest row (and its column) whose text number passes ``test``, across columns."""
    hits = []
    for c in columns:
        mask = c.text & test(c)
        if mask.any():
            hits.append((int(np.argmax(mask)), c))
    return min(hits, key=lambda h: h[0]) if hits else None


def decide_culture(columns: list[_Column], labels: Sequence[str], where: str) -> str:
    """The one culture every text number of ``columns`` can have been written in."""
    bad = _first(columns, lambda c: ~c.readable("en-US") & ~c.readable("de-DE"))
    if bad:
        i, c = bad
        raise GazedriveError(
            f"{where}, {labels[i]}: column {c.name}: {c.tokens[i]!r} is not a number "
            f"({EXPECTED_FORMAT})"
        )
    misfit = {name: _first(columns, lambda c, n=name: ~c.readable(n)) for name in CULTURES}
    fitting = [name for name, hit in misfit.items() if hit is None]
    if len(fitting) == 1:
        return fitting[0]
    if fitting:  # both read every number: fine unless some number means different values
        both = _first(columns, lambda c: c.reads["en-US"] != c.reads["de-DE"])
        if both:
            i, c = both
            raise GazedriveError(
                f"{where}, {labels[i]}: column {c.name}: {c.tokens[i]!r} is "
                f"{c.reads['en-US'][i]:g} in en-US but {c.reads['de-DE'][i]:g} in de-DE, and "
                "no number in the file tells which culture exported it; expected at least "
                "one number with decimals (as OGAMA's N4 format writes them)"
            )
        return "en-US"
    # Neither fits: one number only de-DE can have written, another only en-US.
    order = {id(c): k for k, c in enumerate(columns)}  # same line: in column order
    seen = sorted(
        [(*misfit["en-US"], "de-DE (1.234,5)"), (*misfit["de-DE"], "en-US (1,234.5)")],
        key=lambda h: (h[0], order[id(h[1])]),
    )
    said = [f"{labels[i]}, column {c.name}: {c.tokens[i]!r} is {kind}" for i, c, kind in seen]
    raise GazedriveError(
        f"{where}: numbers in two cultures: {said[0]} but {said[1]}; expected one culture "
        "in the whole file"
    )


def _values(column: _Column, culture: str, labels: Sequence[str], where: str) -> np.ndarray:
    """Final values of a column (NaN where missing), each checked against its field."""
    field = FIELDS[column.name]
    values = np.where(column.text, column.reads[culture], column.given)
    values[column.missing] = np.nan
    with np.errstate(invalid="ignore"):
        outside = ~column.missing & ~((values >= field.low) & (values <= field.high))
        # NaN % 1 is NaN, not 0: missing values are masked out first
        fraction = ~column.missing & ~outside & (values % 1 != 0) & field.whole
    for bad, what in ((outside, "outside the valid range"), (fraction, "not a whole number")):
        if bad.any():
            i = int(np.argmax(bad))
            shown = column.tokens[i] or f"{column.given[i]:g}"
            raise GazedriveError(
                f"{where}, {labels[i]}: column {column.name}: {shown!r} is {what} "
                f"(expected {field.expected})"
            )
    return values


def parse_numbers(
    columns: dict[str, Sequence[Any]], labels: Sequence[str], where: str
) -> dict[str, np.ndarray]:
    """Parse numeric columns (names of :data:`FIELDS`) of one file or table together.

    Empty fields (and a NaN symbol where a field allows it) become NaN. Text numbers may
    carry group separators; their culture (en-US or de-DE) is decided from all the text
    numbers at once. Values stored as numbers (SQLite) are taken as they are. Anything
    unreadable, in two cultures, ambiguous, non-finite or out of range raises a
    GazedriveError naming ``where``, the line or row (``labels``) and the column.
    """
    parsed = [_column(name, values) for name, values in columns.items()]
    culture = decide_culture(parsed, labels, where)
    return {c.name: _values(c, culture, labels, where) for c in parsed}


def numbers(values: Sequence[Any], column: str, labels: Sequence[str], where: str) -> np.ndarray:
    """One numeric column on its own (a database column): see :func:`parse_numbers`."""
    return parse_numbers({column: values}, labels, where)[column]


def read_text(path: Path) -> list[OgamaRecording]:
    """Parse an OGAMA text export into recordings (one per subject and trial)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise GazedriveError(f"{path}: cannot read it ({exc.strerror or exc})") from exc
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("cp1252", errors="replace")  # OGAMA runs on Windows
    lines = [
        (n, line)
        for n, line in enumerate(text.splitlines(), 1)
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
    labels = [f"line {n}" for n in numbers_of_lines]
    where = str(path)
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
        _check_order(samples["time"].to_numpy(), samples["label"].to_list(), where)
    return recordings


def _check_order(time_ms: np.ndarray, labels: list[str], where: str) -> None:
    back = np.flatnonzero(np.diff(time_ms) < 0)
    if len(back):
        i = int(back[0]) + 1
        raise GazedriveError(
            f"{where}, {labels[i]}: Time goes backwards "
            f"({time_ms[i - 1]:g} ms then {time_ms[i]:g} ms)"
        )


def read_database(path: Path, subject: str = "") -> list[OgamaRecording]:
    """Read one subject's trials from an OGAMA project database (SQLite)."""
    try:
        con = sqlite3.connect(path.resolve().as_uri() + "?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise GazedriveError(f"{path}: cannot open the database ({exc})") from exc
    try:
        tables = {
            n.lower(): n
            for (n,) in con.execute("select name from sqlite_master where type='table'")
        }
        for required in ("Subjects", "Trials", "TrialEvents"):
            if required.lower() not in tables:
                raise GazedriveError(f"{path}: not an OGAMA project database (no table {required})")
        subjects = [
            _text(s) for (s,) in con.execute("select SubjectName from Subjects order by ID")
        ]
        subject = choose_subject(subject, subjects, str(path))
        table = tables.get(f"{subject}rawdata".lower())
        if table is None:
            have = sorted(
                n for n in tables.values() if n.lower().endswith("rawdata") and n != "Rawdata"
            )
            raise GazedriveError(
                f"{path}: table '{_one_line(subject)}Rawdata' does not exist "
                f"(subject tables: {_names(have)})"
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
    except sqlite3.DatabaseError as exc:
        raise GazedriveError(f"{path}: cannot read it as an OGAMA database ({exc})") from exc
    finally:
        con.close()
    if not raw:
        raise GazedriveError(
            f"{path}, table {_one_line(table)}: no samples for subject {subject!r}"
        )
    cols = list(zip(*raw, strict=True))
    where = f"{path}, table {_one_line(table)}"
    labels = [f"row ID {i}" for i in cols[0]]
    names = ("TrialSequence", "Time", "PupilDiaX", "PupilDiaY", "GazePosX", "GazePosY")
    v = {n: numbers(cols[k + 1], n, labels, where) for k, n in enumerate(names)}
    for name, what in (("TrialSequence", "empty TrialSequence"), ("Time", "sample without a Time")):
        empty = np.flatnonzero(np.isnan(v[name]))
        if len(empty):
            raise GazedriveError(f"{where}, {labels[empty[0]]}: {what}")
    trial_info = _trials(trials, path)
    ev = pd.DataFrame(events, columns=["id", "trial", "time_ms", "type", "task", "param"])
    for column in ("type", "task", "param"):  # SQLite may hand back NULLs, numbers, blobs
        ev[column] = ev[column].map(_text).astype(object)
    ev_labels = [f"TrialEvents row ID {i}" for i in ev["id"]]
    ev["time_ms"] = numbers(ev["time_ms"].to_list(), "EventTime", ev_labels, str(path))
    ev["label"] = ev_labels
    recordings = []
    for trial in pd.unique(v["TrialSequence"]):
        mask = v["TrialSequence"] == trial
        idx = np.flatnonzero(mask)
        _check_order(v["Time"][idx], [labels[i] for i in idx], where)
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


def _one_line(name: str) -> str:
    """A name from the file as messages show it: as is, or escaped if it would break a line."""
    return name if name.isprintable() else repr(name)[1:-1]


def _names(names: list[str]) -> str:
    return ", ".join(_one_line(n) for n in names) or "none"


def choose_subject(subject: str, subjects: list[str], where: str) -> str:
    if subject:
        match = [s for s in subjects if s.lower() == subject.lower()]
        if not match:
            raise GazedriveError(f"{where}: no subject {subject!r} (subjects: {_names(subjects)})")
        return match[0]
    if len(set(subjects)) != 1:
        raise GazedriveError(
            f"{where}: {len(set(subjects))} subjects ({_names(subjects)}); "
            "choose one with --subject"
        )
    return subjects[0]


def read_recordings(path: str | Path, subject: str = "") -> tuple[list[OgamaRecording], str]:
    """Recordings of one subject from a text export or a database; and the stream source."""
    path = Path(path)
    if not path.is_file():
        raise GazedriveError(f"{path}: no such file")
    with path.open("rb") as fh:
        is_db = fh.read(16) == SQLITE_MAGIC
    if is_db:
        return read_database(path, subject), "ogama-db"
    recordings = read_text(path)
    chosen = choose_subject(subject, sorted({r.subject for r in recordings}), str(path))
    return [r for r in recordings if r.subject == chosen], "ogama-text"
