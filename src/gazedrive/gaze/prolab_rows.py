"""The rows of a Tobii Pro Lab export: the header, the gaze-sample and event rows, their numbers.

The format is described in gazedrive.gaze.tobii_prolab, which turns these rows into recordings.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gazedrive.errors import GazedriveError
from gazedrive.gaze.prolab_columns import (
    PIXEL_UNITS,
    Header,
    check_range,
    parse_numbers,
    time_scale,
)
from gazedrive.gaze.screen_import import MAX_SCREEN_PX, hint, read_text
from gazedrive.gaze.stream import MAX_TIME_S

OPTIONAL_COLUMNS = (
    "sensor", "event", "event value", "validity left", "validity right", "eye movement type",
    "participant name", "recording name",
)  # fmt: skip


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
