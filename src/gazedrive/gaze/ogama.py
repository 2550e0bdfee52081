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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from gazedrive import constants as K
from gazedrive.config import StageConfig
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.ogama_read import read_recordings
from gazedrive.gaze.ogama_recording import OgamaRecording
from gazedrive.gaze.screen_import import by_key, check_frame_rect, plan_episodes, to_frame
from gazedrive.gaze.stream import GazeStream, refuse_existing, refuse_mixed_sources, write_stream

__all__ = ["OgamaImportConfig", "import_ogama", "read_recordings", "to_stream"]


@dataclass(frozen=True)
class OgamaImportConfig(StageConfig):
    frame_rect: tuple = (0.0, 0.0, 96.0, 96.0)  # left, top, width, height in screen pixels
    marker_keys: dict = field(default_factory=lambda: {"start": "F5", "end": "F6"})
    subject: str = ""  # "" = the only subject of the recording
    episode_map: dict = field(default_factory=dict)  # TrialSequence → episode; {} = in order
    event_time: str = "trial"  # "trial": TrialStartTime + EventTime; "absolute": EventTime

    def __post_init__(self) -> None:
        object.__setattr__(self, "frame_rect", check_frame_rect(self.frame_rect))
        if not self.marker_keys:
            raise ValueError("marker_keys must name at least one marker, e.g. start=F5")
        object.__setattr__(
            self, "marker_keys", {str(k): str(v) for k, v in self.marker_keys.items()}
        )
        episode_map = {int(k): int(v) for k, v in self.episode_map.items()}
        if len(episode_map) != len(self.episode_map):  # 1 and "01": one trial, two episodes
            raise ValueError(f"episode_map names a trial twice: {self.episode_map}")
        object.__setattr__(self, "episode_map", episode_map)
        if self.event_time not in ("trial", "absolute"):
            raise ValueError(f"event_time must be 'trial' or 'absolute', got {self.event_time!r}")


def to_stream(
    rec: OgamaRecording, config: OgamaImportConfig, frame_size: tuple[int, int], source: str
) -> GazeStream:
    """Screen pixels → frame pixels, blinks → invalid, key presses → sync markers."""
    x, y = to_frame(rec.gaze, config.frame_rect, frame_size)
    t = rec.time_ms / 1000.0
    stream = GazeStream(
        t=t,
        x=x,
        y=y,
        valid=np.isfinite(x) & np.isfinite(y) & ~_blinks(rec),
        source=source,
        rate_hz=_sample_rate(t),
        markers=_sync_markers(rec, config),
        extra={
            "subject": rec.subject,
            "trial_sequence": rec.trial_sequence,
            "trial_id": rec.trial_id,
            "trial_name": rec.trial_name,
            "file": rec.where,
            "config": config.to_dict(),
        },
    )
    stream.check(rec.where)
    return stream


def _blinks(rec: OgamaRecording) -> np.ndarray:
    """Samples at screen (0, 0), or with no pupil where the tracker records pupils."""
    blink = (rec.gaze[:, 0] == 0) & (rec.gaze[:, 1] == 0)
    has_pupil = np.nan_to_num(rec.pupil).any()
    if has_pupil:  # trackers without pupil data write zeros everywhere; only then ignore it
        blink |= np.nan_to_num(rec.pupil).max(1) <= 0
    return blink


def _sample_rate(t: np.ndarray) -> float:
    """The median rate of the sample times (s); 60 Hz for fewer than two distinct times."""
    return 1.0 / float(np.median(np.diff(t))) if len(t) > 1 and np.median(np.diff(t)) > 0 else 60.0


def _sync_markers(rec: OgamaRecording, config: OgamaImportConfig) -> dict[str, float]:
    """The first press of each of ``config.marker_keys``, in seconds on the tracker clock;
    refused (one line) where none was pressed or a press has no time."""
    markers = {}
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
    for name, key in config.marker_keys.items():
        hit = ev[down & (keys.str.lower() == key.lower())]
        if len(hit):
            markers[name] = _marker_time(rec, config, hit, key)
    if not markers:
        wanted = ", ".join(f"{k} ({n})" for n, k in config.marker_keys.items())
        raise GazedriveError(
            f"{rec.where}: no key press of {wanted}; the stream could not be "
            "synchronised. Map the keys you pressed with --marker-key NAME=KEY"
        )
    return markers


def _marker_time(
    rec: OgamaRecording, config: OgamaImportConfig, hit: pd.DataFrame, key: str
) -> float:
    """Seconds of the first of the key's event rows ``hit``, made absolute for trial times."""
    t = float(hit["time_ms"].iloc[0])
    if not math.isfinite(t):  # an event row whose EventTime was left empty
        raise GazedriveError(f"{rec.where}, {hit['label'].iloc[0]}: key {key} has no EventTime")
    if config.event_time == "trial":
        if not np.isfinite(rec.start_ms):
            raise GazedriveError(
                f"{rec.where}: no TrialStartTime, so the time of key {key} "
                "is unknown; pass --event-time absolute if it is absolute"
            )
        t += rec.start_ms
    return t / 1000.0


def import_ogama(
    path: str | Path, root: str | Path, config: OgamaImportConfig, overwrite: bool = False
) -> dict[int, Path]:
    """Import every mapped trial as an episode's gaze stream; return episode → file written."""
    reader = DatasetReader(root)
    recordings, source = read_recordings(path, config.subject)
    height, width = reader.dataset_info.height, reader.dataset_info.width
    episodes = reader.episode_indices()
    by_trial = by_key(
        sorted(recordings, key=lambda r: r.trial_sequence),
        lambda r: r.trial_sequence,
        Path(path),
        "trial",
    )
    plan = plan_episodes(
        list(by_trial), episodes, config.episode_map, Path(path), Path(root), "trial"
    )
    streams = {
        ep: to_stream(by_trial[trial], config, (width, height), source)
        for trial, ep in plan.items()
    }
    refuse_existing(root, list(streams), overwrite)
    refuse_mixed_sources(root, list(streams), config)
    written = {ep: write_stream(root, ep, s) for ep, s in streams.items()}
    config.save(Path(root) / K.GAZE_DIR / "config.json")
    return written
