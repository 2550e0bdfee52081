"""Read a Tobii Pro Lab data export (TSV) into screen-pixel recordings.

Pro Lab's "Data Export" writes one tab-separated file (UTF-8, with or without a BOM, or
UTF-16 with a BOM): a header row naming the columns, units in brackets in current versions
(``Recording timestamp [μs]`` or ``[ms]``, ``Gaze point X [DACS px]``; older versions write
none, or ``(DACSpx)``), then one row per sensor sample or event on the recording's clock.
What we read:

- ``Recording timestamp``: the clock of samples and events (the recording's own time line);
  a header without a unit is refused unless ``time_unit`` says ms or us.
- ``Sensor``: rows of ``Eye Tracker`` are gaze samples; other sensors (Mouse, Gyroscope,
  Accelerometer, ...) are skipped; rows with an ``Event`` are events.
- ``Gaze point X`` / ``Gaze point Y`` in display-area pixels (DACS px, origin top left):
  Pro Lab's combined point of the valid eyes. Empty on lost samples.
- ``Validity left`` / ``Validity right`` (``Valid`` / ``Invalid``): a sample counts only if
  an eye is valid; ``Eye movement type`` ``EyesNotFound`` is never valid.
- ``Event`` / ``Event value`` (e.g. ``KeyboardEvent`` / ``F5``): sync markers are matched
  against the value, the event name, or ``Event:value``.
- ``Participant name``, ``Recording name``: one recording (of the chosen participant) is one
  episode; ``Recording resolution width/height`` give the screen size.

Pro Lab writes every column on every row (an empty cell is an empty field), so a row with
fewer fields than the header, or more that are not empty, is refused by its line number.
Numbers are read as Pro Lab writes them in the exporting machine's locale: a decimal point
or a decimal comma, never group separators. A file with both is refused. Every problem is a
one-line :class:`~gazedrive.errors.GazedriveError` naming the file, line and column.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.screen import (
    MAX_SCREEN_PX,
    ScreenImportConfig,
    ScreenRecording,
    attach,
    choose_subject,
    hint,
    read_text,
)
from gazedrive.gaze.stream import MAX_TIME_S

SOURCE = "tobii-prolab"

# Columns: names with their units, and the text numbers in the cells.

TIME_UNITS = {"ms": 1e-3, "μs": 1e-6, "µs": 1e-6, "us": 1e-6}
PIXEL_UNITS = ("", "dacs px", "dacspx", "px")
_UNIT = re.compile(r"^(.*?)\s*(?:\[([^\]]*)\]|\(([^)]*)\))\s*$")
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:[.,][0-9]+)?|[.,][0-9]+)")


def split_unit(name: str) -> tuple[str, str]:
    """``'Gaze point X [DACS px]'`` → ``('gaze point x', 'dacs px')`` (lower case)."""
    match = _UNIT.match(name.strip())
    if not match:
        return name.strip().lower(), ""
    return match.group(1).strip().lower(), (match.group(2) or match.group(3) or "").strip().lower()


class Header:
    """Column positions by name (any unit suffix), refusing duplicates and wrong units."""

    def __init__(self, names: list[str], where: str) -> None:
        self.names, self.where = names, where
        self.parts = [split_unit(n) for n in names]

    def find(
        self, base: str, units: tuple[str, ...] | None = None, need: bool = False
    ) -> int | None:
        """The position of column ``base`` (any case; spelled as Pro Lab does, for messages)."""
        hits = [i for i, (b, _) in enumerate(self.parts) if b == base.lower()]
        if units is not None:
            fit = [i for i in hits if self.parts[i][1] in units]
            if hits and not fit:
                raise GazedriveError(
                    f"{self.where}: column {self.names[hits[0]]!r} is not in pixels; "
                    "export the gaze point in DACS px"
                )
            hits = fit
        if len(hits) > 1:
            raise GazedriveError(f"{self.where}: column {self.names[hits[1]]!r} appears twice")
        if not hits and need:
            raise GazedriveError(f"{self.where}: missing column {base!r}")
        return hits[0] if hits else None


def time_scale(header: Header, col: int, time_unit: str) -> float:
    unit = header.parts[col][1]
    if unit:
        if unit not in TIME_UNITS:
            raise GazedriveError(
                f"{header.where}: column {header.names[col]!r} has unit {unit!r}; expected ms or μs"
            )
        return TIME_UNITS[unit]
    if not time_unit:
        raise GazedriveError(
            f"{header.where}: column {header.names[col]!r} does not say its unit; "
            "pass --time-unit ms or --time-unit us (Pro Lab's export settings say which)"
        )
    return TIME_UNITS[time_unit]


def parse_numbers(columns: dict[str, list[tuple[str, str]]], where: str) -> dict[str, np.ndarray]:
    """Text numbers (label, token) per column → float64 (NaN where empty), one decimal mark
    for the whole file."""
    marks: dict[str, tuple[str, str, str]] = {}
    for name, cells in columns.items():
        for label, token in cells:
            if token and not _NUMBER.fullmatch(token):
                raise GazedriveError(
                    f"{where}, {label}: column {name}: {token!r} is not a number "
                    "(expected digits with a decimal point or comma, such as 961 or 3,25)"
                )
            for mark in ".,":
                if mark in token and mark not in marks:
                    marks[mark] = (label, name, token)
    if len(marks) == 2:
        (la, na, ta), (lb, nb, tb) = sorted(marks.values())
        raise GazedriveError(
            f"{where}: a decimal point and a decimal comma in one file ({la}, column {na}: "
            f"{ta!r}; {lb}, column {nb}: {tb!r}); expected one locale in the whole export"
        )
    return {
        name: np.array(
            [float(t.replace(",", ".")) if t else np.nan for _, t in cells], dtype=np.float64
        )
        for name, cells in columns.items()
    }


def check_range(
    values: np.ndarray, bound: float, labels: list[str], name: str, where: str, what: str
) -> None:
    bad = ~np.isnan(values) & ~(np.abs(values) <= bound)
    if bad.any():
        i = int(np.argmax(bad))
        raise GazedriveError(
            f"{where}, {labels[i]}: column {name}: {values[i]:g} is outside the valid range "
            f"(expected {what})"
        )


# Rows: the header, the gaze-sample and event rows, their numbers.

OPTIONAL_COLUMNS = (
    "sensor",
    "event",
    "event value",
    "validity left",
    "validity right",
    "eye movement type",
    "participant name",
    "recording name",
)


@dataclass
class Rows:
    """The export's rows that are gaze samples or events, with their columns."""

    where: str
    names: list[str]  # the header's column names as written
    time: int  # column positions
    x: int
    y: int
    width: int | None
    height: int | None
    optional: dict[str, int | None]  # OPTIONAL_COLUMNS → position (None: absent)
    kept: list[tuple[bool, list[str]]]  # (is a sample, fields) per kept row
    labels: list[str]  # "line n" per kept row

    def cell(self, fields: list[str], key: str) -> str:
        col = self.optional[key]
        return fields[col] if col is not None else ""


def _read_header(path: Path, text: str, lines: list[str]) -> tuple[int, Header]:
    """(line index, header) of the first non-blank line, which must name Pro Lab's columns."""
    where = str(path)
    start = next((n for n, line in enumerate(lines) if line.strip()), None)
    if start is None:
        raise GazedriveError(
            f"{where}: empty file (expected a Pro Lab header row){hint(path, text, 'Pro Lab')}"
        )
    header = Header([c.strip() for c in lines[start].split("\t")], f"{where}, line {start + 1}")
    if header.find("recording timestamp") is None:
        raise GazedriveError(
            f"{where}, line {start + 1}: not a Tobii Pro Lab export (no 'Recording timestamp' "
            f"column in a tab-separated header){hint(path, text, 'Pro Lab')}"
        )
    return start, header


def _split_rows(lines: list[str], start: int, width: int, where: str) -> list[tuple[str, list]]:
    """(label, fields cut to the header's width) of each non-blank line after the header."""
    rows = []
    for n, line in enumerate(lines[start + 1 :], start + 2):
        if not line.strip():
            continue
        fields = line.split("\t")
        # Pro Lab writes every column on every row, an empty cell as nothing between two tabs,
        # so a shorter row is a line cut or damaged after export: which of its fields moved is
        # unknown, and padding it would read a cut sample as a lost one (or its participant as
        # ""). Extra fields are accepted only when empty (a trailing tab adds one).
        if len(fields) < width or (len(fields) > width and any(f.strip() for f in fields[width:])):
            raise GazedriveError(f"{where}, line {n}: {len(fields)} fields, the header has {width}")
        rows.append((f"line {n}", [f.strip() for f in fields[:width]]))
    if not rows:
        raise GazedriveError(f"{where}: header only, no samples")
    return rows


def _keep_rows(rows: list[tuple[str, list]], optional: dict[str, int | None], where: str):
    """(kept, labels): gaze samples and events; other sensors' rows are dropped."""
    kept, labels = [], []
    for label, f in rows:
        c_sensor, c_event = optional["sensor"], optional["event"]
        sensor = f[c_sensor].lower() if c_sensor is not None else ""
        event = f[c_event] if c_event is not None else ""
        sample = sensor == "eye tracker" if c_sensor is not None else not event
        if not sample and not event:
            if c_sensor is not None and sensor:
                continue  # another sensor (mouse, gyroscope, ...): not gaze
            raise GazedriveError(f"{where}, {label}: row is neither a gaze sample nor an event")
        kept.append((sample, f))
        labels.append(label)
    if not kept:
        raise GazedriveError(f"{where}: no gaze samples (rows of Sensor 'Eye Tracker')")
    return kept, labels


def read_rows(path: Path, time_unit: str) -> tuple[Rows, float]:
    """The export's header and kept rows, and the time column's scale to seconds."""
    text = read_text(path)
    lines = [line.rstrip("\r") for line in text.split("\n")]
    start, header = _read_header(path, text, lines)
    c_time = header.find("Recording timestamp", need=True)
    c_x = header.find("Gaze point X", PIXEL_UNITS, need=True)
    c_y = header.find("Gaze point Y", PIXEL_UNITS, need=True)
    optional = {key: header.find(key) for key in OPTIONAL_COLUMNS}
    c_w = header.find("recording resolution width", PIXEL_UNITS)
    c_h = header.find("recording resolution height", PIXEL_UNITS)
    scale = time_scale(header, c_time, time_unit)
    rows = _split_rows(lines, start, len(header.names), str(path))
    kept, labels = _keep_rows(rows, optional, str(path))
    table = Rows(str(path), header.names, c_time, c_x, c_y, c_w, c_h, optional, kept, labels)
    return table, scale


def read_numbers(rows: Rows, scale: float):
    """(t in s, gaze (N, 2) px, [screen widths, heights] or None each), range-checked."""
    names, labels, where = rows.names, rows.labels, rows.where
    cols = {names[rows.time]: rows.time, names[rows.x]: rows.x, names[rows.y]: rows.y}
    cols.update({names[c]: c for c in (rows.width, rows.height) if c is not None})
    num = parse_numbers(
        {
            name: [(lab, f[c]) for lab, (_, f) in zip(labels, rows.kept, strict=True)]
            for name, c in cols.items()
        },
        where,
    )
    t = num[names[rows.time]] * scale
    check_range(t, MAX_TIME_S, labels, names[rows.time], where, f"a time within ±{MAX_TIME_S:g} s")
    gaze = np.stack([num[names[rows.x]], num[names[rows.y]]], 1)
    for k, c in enumerate((rows.x, rows.y)):
        check_range(
            gaze[:, k], MAX_SCREEN_PX, labels, names[c], where, f"pixels within ±{MAX_SCREEN_PX}"
        )
    size = [num[names[c]] if c is not None else None for c in (rows.width, rows.height)]
    for values, c in zip(size, (rows.width, rows.height), strict=True):
        if values is not None:
            bad = ~np.isnan(values) & ~(
                (values >= 1) & (values <= MAX_SCREEN_PX) & (values % 1 == 0)
            )
            if bad.any():
                i = int(np.argmax(bad))
                raise GazedriveError(
                    f"{where}, {labels[i]}: column {names[c]}: {values[i]:g} is not a screen size "
                    f"(expected whole pixels in 1..{MAX_SCREEN_PX})"
                )
    return t, gaze, size


def validity(rows: Rows, gaze: np.ndarray) -> np.ndarray:
    """A sample counts when its point is finite, an eye is valid and the eyes were found."""
    valid = np.isfinite(gaze).all(1)
    eyes = [
        c
        for c in (rows.optional["validity left"], rows.optional["validity right"])
        if c is not None
    ]
    if eyes:
        seen_valid = np.zeros(len(rows.kept), dtype=bool)
        for c in eyes:
            for i, (label, (_, f)) in enumerate(zip(rows.labels, rows.kept, strict=True)):
                value = f[c].lower()
                if value not in ("valid", "invalid", ""):
                    raise GazedriveError(
                        f"{rows.where}, {label}: column {rows.names[c]}: {f[c]!r} is not a "
                        "validity (expected Valid or Invalid)"
                    )
                seen_valid[i] |= value == "valid"
        valid &= seen_valid
    c_type = rows.optional["eye movement type"]
    if c_type is not None:
        valid &= np.array([f[c_type].lower() != "eyesnotfound" for _, f in rows.kept])
    return valid


# Rows → recordings.


@dataclass(frozen=True)
class ProLabImportConfig(ScreenImportConfig):
    participant: str = ""  # "" = the only participant of the export
    # "" = from the header; "ms" or "us" when the header has no unit.
    time_unit: str = field(default="", metadata={"choices": ("", "ms", "us")})


def _recording(rows: Rows, key: str, idx: np.ndarray, t, gaze, valid, size, chosen: str):
    """One recording (the kept rows ``idx``) as a ScreenRecording."""
    is_sample = np.array([s for s, _ in rows.kept])
    samples = idx[is_sample[idx]]
    rec_where = f"{rows.where} (participant {chosen!r}, recording {key!r})"
    if not len(samples):
        raise GazedriveError(f"{rec_where}: no gaze samples (rows of Sensor 'Eye Tracker')")
    back = np.flatnonzero(np.diff(t[samples]) < 0)
    if len(back):
        i, j = samples[back[0]], samples[back[0] + 1]
        raise GazedriveError(
            f"{rows.where}, {rows.labels[j]}: {rows.names[rows.time]} goes backwards "
            f"({t[i]:.6f} s then {t[j]:.6f} s)"
        )
    events = []
    for i in idx:
        f = rows.kept[i][1]
        event, value = rows.cell(f, "event"), rows.cell(f, "event value")
        if event:
            texts = (f"{event}:{value}" if value else event, value, event)
            events.append((float(t[i]), tuple(s for s in texts if s), rows.labels[i]))
    screen = None
    if size[0] is not None and size[1] is not None:
        w, h = size[0][idx], size[1][idx]
        given = np.flatnonzero(~np.isnan(w) & ~np.isnan(h))
        if len(given):
            screen = (int(w[given[0]]), int(h[given[0]]))
    return ScreenRecording(
        key=key,
        t=t[samples],
        gaze=gaze[samples],
        valid=valid[samples],
        events=events,
        where=rec_where,
        screen_size=screen,
        extra={"participant": chosen},
    )


def read_prolab(path: str | Path, config: ProLabImportConfig) -> list[ScreenRecording]:
    """The chosen participant's recordings in a Pro Lab export, in file order."""
    rows, scale = read_rows(Path(path), config.time_unit)
    t, gaze, size = read_numbers(rows, scale)
    valid = validity(rows, gaze)
    no_time = np.flatnonzero(np.isnan(t))
    if len(no_time):
        i = int(no_time[0])
        kind = "sample" if rows.kept[i][0] else "event"
        raise GazedriveError(
            f"{rows.where}, {rows.labels[i]}: {kind} without a {rows.names[rows.time]}"
        )
    who = [rows.cell(f, "participant name") for _, f in rows.kept]
    chosen = choose_subject(
        config.participant, sorted(set(who)), rows.where, what="participant", flag="--participant"
    )
    groups: dict[str, list[int]] = {}
    for i, (_, f) in enumerate(rows.kept):
        if who[i] == chosen:
            groups.setdefault(rows.cell(f, "recording name") or "1", []).append(i)
    return [
        _recording(rows, key, np.array(idx), t, gaze, valid, size, chosen)
        for key, idx in groups.items()
    ]


def import_prolab(
    path: str | Path, root: str | Path, config: ProLabImportConfig, overwrite: bool = False
) -> dict[int, Path]:
    """Import every mapped recording as an episode's gaze stream; return episode → file."""
    return attach(read_prolab(path, config), path, root, config, SOURCE, overwrite)
