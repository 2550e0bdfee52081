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

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gazedrive.errors import GazedriveError
from gazedrive.gaze.ogama_recording import choose_subject
from gazedrive.gaze.prolab_rows import Rows, read_numbers, read_rows, validity
from gazedrive.gaze.screen_import import ScreenImportConfig, ScreenRecording, attach

SOURCE = "tobii-prolab"


@dataclass(frozen=True)
class ProLabImportConfig(ScreenImportConfig):
    participant: str = ""  # "" = the only participant of the export
    time_unit: str = ""  # "" = from the header; "ms" or "us" when the header has no unit

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.time_unit not in ("", "ms", "us"):
            raise ValueError(f"time_unit must be 'ms' or 'us', got {self.time_unit!r}")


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
