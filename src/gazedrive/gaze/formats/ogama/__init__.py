"""Import gaze recorded with OGAMA (OpenGazeAndMouseAnalyzer): text export or project database.

Both carry raw samples (``Time`` in ms on the tracker clock, ``GazePosX/Y`` in screen pixels,
``PupilDiaX/Y``) and trial events; a key press (``EventType`` Key, ``EventTask`` Down,
``EventParam`` "Key: F5") logged by OGAMA is a sync marker. OGAMA stores an event's time
relative to its trial's start (``TrialStartTime`` + ``EventTime``: OGAMA's TrialEvent.Time is
"with respect to the trial's starting time"); ``event_time="absolute"`` reads it as is.

- Text export: ``#`` comment lines, a header row (tab- or ``;``-separated, ending with the
  separator), then rows; event rows have empty gaze fields. Numbers are read as OGAMA
  writes them (.NET "N4"/"N2" in the exporting machine's culture, group separators
  included): en-US ``1,121.2315`` or de-DE ``1.121,2315``. The culture is decided from all
  the numbers of the file together; a file mixing both, or one whose numbers could be
  either (every one like ``1,234``), is refused. Times must lie within ±1e13 ms, positions
  and pupil sizes within ±100,000, TrialSequence must be a whole number in 0..2³¹−1.
- Project database (SQLite): samples in ``<Subject>Rawdata``, trials in ``Trials``, events in
  ``TrialEvents`` (the schema of OGAMA's empty OgamaDatabaseTemplate.db).

A gaze point of (0, 0), or a pupil diameter of 0 in a recording that has pupil data, is a
blink or a lost eye: the sample is kept as invalid. Screen pixels map to frame pixels through
the rectangle the frame occupied on the screen. One trial (subject + TrialSequence) becomes
one episode's stream. Every input is checked in full before any file is written.

The readers (:mod:`.text`, :mod:`.database`) hand on :class:`~.recording.OgamaRecording`
trials; :func:`screen_recording` turns one into the shared
:class:`~gazedrive.gaze.formats.screen.ScreenRecording`, and the shared screen import
(:func:`~gazedrive.gaze.formats.screen.attach`) does the rest as for every other format:
frame pixels, sync markers, one trial per episode, nothing written until all are checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.ogama.database import read_database
from gazedrive.gaze.formats.ogama.recording import OgamaRecording
from gazedrive.gaze.formats.ogama.text import read_text
from gazedrive.gaze.formats.screen import (
    SQLITE_MAGIC,
    ScreenImportConfig,
    ScreenRecording,
    attach,
    choose_subject,
)
from gazedrive.gaze.formats.screen import to_stream as screen_to_stream
from gazedrive.gaze.stream import GazeStream

__all__ = ["OgamaImportConfig", "import_ogama", "read_recordings", "screen_recording", "to_stream"]


@dataclass(frozen=True)
class OgamaImportConfig(ScreenImportConfig):
    """The shared screen-import options (markers are key names here) and OGAMA's own."""

    # OGAMA records no screen size, so there is no player rectangle to fall back on.
    frame_rect: tuple | None = (0.0, 0.0, 96.0, 96.0)
    subject: str = ""  # "" = the only subject of the recording
    # "trial": TrialStartTime + EventTime; "absolute": EventTime as stored.
    event_time: str = field(default="trial", metadata={"choices": ("trial", "absolute")})

    MARKER_FLAG: ClassVar[str] = "--marker-key"  # the CLI's name for markers (keys pressed)

    def __post_init__(self) -> None:
        if self.frame_rect is None:
            raise ValueError("frame_rect is needed: OGAMA does not record the screen size")
        # Trials are TrialSequence numbers: 1 and "01" are one trial.
        try:
            episode_map = {str(int(k)): v for k, v in self.episode_map.items()}
        except (TypeError, ValueError) as exc:
            raise ValueError(f"episode_map keys must be TrialSequence numbers: {exc}") from exc
        if len(episode_map) != len(self.episode_map):
            raise ValueError(f"episode_map names a trial twice: {self.episode_map}")
        object.__setattr__(self, "episode_map", episode_map)
        super().__post_init__()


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


def screen_recording(rec: OgamaRecording, config: OgamaImportConfig) -> ScreenRecording:
    """One OGAMA trial as the shared screen import takes it: seconds, key presses as events."""
    return ScreenRecording(
        key=str(rec.trial_sequence),
        t=rec.time_ms / 1000.0,
        gaze=rec.gaze,
        valid=~_blinks(rec),
        events=_key_presses(rec, config),
        where=rec.where,
        extra={
            "subject": rec.subject,
            "trial_sequence": rec.trial_sequence,
            "trial_id": rec.trial_id,
            "trial_name": rec.trial_name,
        },
    )


def to_stream(
    rec: OgamaRecording, config: OgamaImportConfig, frame_size: tuple[int, int], source: str
) -> GazeStream:
    """Screen pixels → frame pixels, blinks → invalid, key presses → sync markers."""
    return screen_to_stream(screen_recording(rec, config), config, frame_size, source)


def _blinks(rec: OgamaRecording) -> np.ndarray:
    """Samples at screen (0, 0), or with no pupil where the tracker records pupils."""
    blink = (rec.gaze[:, 0] == 0) & (rec.gaze[:, 1] == 0)
    has_pupil = np.nan_to_num(rec.pupil).any()
    if has_pupil:  # trackers without pupil data write zeros everywhere; only then ignore it
        blink |= np.nan_to_num(rec.pupil).max(1) <= 0
    return blink


def _key_presses(rec: OgamaRecording, config: OgamaImportConfig) -> list:
    """Key-down events as (seconds on the tracker clock, (key,), row label). The first press
    of each marker key must have a time (refused in one line otherwise); later presses and
    other keys are listed for messages, with NaN where their time is unknown."""
    ev = rec.events
    keys = (
        ev["param"]
        .astype(str)
        .str.replace(r"^\s*key\s*:\s*", "", case=False, regex=True)
        .str.strip()
    )
    down = (ev["type"].astype(str).str.lower() == "key") & (
        ev["task"].astype(str).str.lower() == "down"
    )
    wanted = {key.strip().lower() for key in config.markers.values()}
    seen: set[str] = set()
    events = []
    for i in np.flatnonzero(down.to_numpy()):
        key, label = keys.iloc[i], str(ev["label"].iloc[i])
        first_marker = key.lower() in wanted and key.lower() not in seen
        seen.add(key.lower())
        time = _event_seconds(rec, config, float(ev["time_ms"].iloc[i]), key, label, first_marker)
        events.append((time, (key,), label))
    return events


def _event_seconds(
    rec: OgamaRecording,
    config: OgamaImportConfig,
    t: float,
    key: str,
    label: str,
    required: bool,
) -> float:
    """Seconds of an event, made absolute for trial times; NaN (or refused if ``required``)
    when the time is unknown."""
    if not math.isfinite(t):  # an event row whose EventTime was left empty
        if required:
            raise GazedriveError(f"{rec.where}, {label}: key {key} has no EventTime")
        return math.nan
    if config.event_time == "trial":
        if not np.isfinite(rec.start_ms):
            if required:
                raise GazedriveError(
                    f"{rec.where}: no TrialStartTime, so the time of key {key} "
                    "is unknown; pass --event-time absolute if it is absolute"
                )
            return math.nan
        t += rec.start_ms
    return t / 1000.0


def import_ogama(
    path: str | Path, root: str | Path, config: OgamaImportConfig, overwrite: bool = False
) -> dict[int, Path]:
    """Import every mapped trial as an episode's gaze stream; return episode → file written."""
    recordings, source = read_recordings(path, config.subject)
    ordered = sorted(recordings, key=lambda r: r.trial_sequence)
    screen = [screen_recording(rec, config) for rec in ordered]
    return attach(screen, path, root, config, source, overwrite=overwrite, what="trial")
