"""Live gaze from a Tobii Pro eye tracker (optional extra ``gazedrive[tobii]``).

:class:`TobiiRecorder` subscribes to ``tobii_research.EYETRACKER_GAZE_DATA`` as
dictionaries and keeps, per sample, ``system_time_stamp`` (µs, the SDK's system clock: the
stream's clock), ``left_/right_gaze_point_on_display_area`` (normalised display-area
coordinates, (0, 0) top-left) and ``left_/right_gaze_point_validity``. A sample's point is
the mean of its valid eyes (one eye if only one is valid; invalid if neither, or NaN), mapped
into frame pixels through the rectangle the frame occupies on the display. Markers are
logged on the same clock (``tobii_research.get_system_time_stamp``).

:func:`record_tobii` shows a recorded episode full screen at the simulator's frame rate
while recording, logging "start" when the first frame appears and "end" when the last one
does (the episode's ``sync_markers`` are the sim times of those frames), then writes the
stream through the same writer as every other source.

The recorder takes any object with the SDK's ``subscribe_to`` / ``unsubscribe_from``, which
is how it is tested here without a tracker. It has not been run with a physical tracker.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gazedrive import constants
from gazedrive.config import StageConfig
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.screen import fit_rect
from gazedrive.gaze.stream import (
    GazeStream,
    refuse_existing,
    refuse_mixed_sources,
    write_stream,
)

FIELDS = (
    "system_time_stamp",
    "left_gaze_point_on_display_area",
    "left_gaze_point_validity",
    "right_gaze_point_on_display_area",
    "right_gaze_point_validity",
)


def load_sdk() -> Any:
    """Import the Tobii Pro SDK or explain how to get it."""
    try:
        import tobii_research
    except ImportError as exc:
        raise GazedriveError(
            "the Tobii Pro SDK (tobii_research) is not installed: pip install 'gazedrive[tobii]' "
            "(Tobii publishes wheels for Python 3.10 only)"
        ) from exc
    return tobii_research


def find_tracker(sdk: Any, serial: str = "") -> Any:
    trackers = list(sdk.find_all_eyetrackers())
    if serial:
        trackers = [t for t in trackers if getattr(t, "serial_number", "") == serial]
    if not trackers:
        raise GazedriveError(
            "no Tobii eye tracker found"
            + (f" with serial {serial}" if serial else "")
            + "; is it connected and is Tobii Pro Eye Tracker Manager set up?"
        )
    return trackers[0]


class TobiiRecorder:
    """Collect gaze samples and markers from an eye tracker object with the SDK's interface."""

    def __init__(
        self,
        eyetracker: Any,
        frame_rect: tuple[float, float, float, float],
        frame_size: tuple[int, int],
        stream_id: Any = None,
        clock: Callable[[], int] | None = None,
    ) -> None:
        """``frame_rect``: left, top, width, height of the frame in normalised display-area
        coordinates; ``frame_size``: the frame's (width, height) in pixels; ``clock``: the
        SDK's system time in µs (``tobii_research.get_system_time_stamp`` by default)."""
        if stream_id is None or clock is None:
            sdk = load_sdk()
            stream_id = sdk.EYETRACKER_GAZE_DATA if stream_id is None else stream_id
            clock = sdk.get_system_time_stamp if clock is None else clock
        if frame_rect[2] <= 0 or frame_rect[3] <= 0:
            raise GazedriveError(f"frame rectangle must have a positive size, got {frame_rect}")
        self.eyetracker, self.stream_id, self.clock = eyetracker, stream_id, clock
        self.frame_rect, self.frame_size = tuple(map(float, frame_rect)), frame_size
        self._samples: list[tuple] = []
        self._markers: dict[str, int] = {}
        self._lock = threading.Lock()
        self._subscribed = False

    def _on_gaze(self, data: dict) -> None:  # called on the SDK's thread
        row = tuple(data.get(k) for k in FIELDS)
        with self._lock:
            self._samples.append(row)

    def start(self) -> None:
        self.eyetracker.subscribe_to(self.stream_id, self._on_gaze, as_dictionary=True)
        self._subscribed = True

    def stop(self) -> None:
        if self._subscribed:
            self.eyetracker.unsubscribe_from(self.stream_id, self._on_gaze)
            self._subscribed = False

    def __enter__(self) -> TobiiRecorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def mark(self, name: str) -> None:
        """Log a sync marker now, on the tracker's clock."""
        self._markers[name] = int(self.clock())

    def to_stream(self) -> GazeStream:
        with self._lock:
            rows = list(self._samples)
        if not rows:
            raise GazedriveError("the eye tracker delivered no gaze samples; check its connection")
        t = np.array([r[0] for r in rows], dtype=np.float64) / 1e6
        left = _points([r[1] for r in rows])
        right = _points([r[3] for r in rows])
        lv = np.array([r[2] == 1 for r in rows]) & np.isfinite(left).all(1)
        rv = np.array([r[4] == 1 for r in rows]) & np.isfinite(right).all(1)
        both = lv[:, None] & rv[:, None]
        norm = np.where(both, (left + right) / 2, np.where(lv[:, None], left, right))
        valid = lv | rv
        x0, y0, w, h = self.frame_rect
        fw, fh = self.frame_size
        order = np.argsort(t, kind="stable")  # the SDK delivers in order; be safe anyway
        x = (norm[:, 0] - x0) / w * fw
        y = (norm[:, 1] - y0) / h * fh
        dt = np.diff(t[order])
        rate = 1.0 / float(np.median(dt)) if len(dt) and np.median(dt) > 0 else float("nan")
        return GazeStream(
            t=t[order],
            x=x[order],
            y=y[order],
            valid=valid[order],
            source="tobii",
            rate_hz=rate if np.isfinite(rate) else 60.0,
            markers={k: v / 1e6 for k, v in self._markers.items()},
            extra={
                "frame_rect_on_display": list(self.frame_rect),
                "clock": "tobii_research system_time_stamp",
            },
        )


def _points(values: list) -> np.ndarray:
    out = np.full((len(values), 2), np.nan)
    for i, v in enumerate(values):  # tuples from the SDK; None or NaN when the eye is lost
        if v is not None and len(v) >= 2:
            out[i] = v[0], v[1]
    return out


def watch_episode(
    frames: np.ndarray,
    fps: float,
    screen: Any,
    rect: tuple[int, int, int, int],
    mark: Callable[[str], None],
    realtime: bool = True,
    events: Callable[[], list] | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> bool:
    """Play frames into ``rect`` of ``screen``; mark start and end. False if Esc stopped it."""
    import pygame

    events = events or pygame.event.get
    ticker = pygame.time.Clock()
    for i, frame in enumerate(frames):
        for e in events():
            if e.type == pygame.QUIT or (e.type == pygame.KEYDOWN and e.key == pygame.K_ESCAPE):
                return False  # no "end": the last frame of the episode was never shown
        surface = pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        screen.fill((0, 0, 0))
        screen.blit(pygame.transform.scale(surface, rect[2:]), rect[:2])
        pygame.display.flip()
        if i == 0:
            mark("start")
        if i == len(frames) - 1:
            mark("end")
        if on_frame is not None:
            on_frame(i)
        if realtime:
            ticker.tick(fps)
    return True


@dataclass(frozen=True)
class TobiiLiveConfig(StageConfig):
    """``gaze/config.json`` of streams recorded live with a Tobii Pro tracker.

    Where the frame was on the display is stored in each stream (it follows the screen the
    recording ran on), so the file says only the source; it keeps a dataset from mixing live
    Tobii streams with synthetic or imported ones under one config (docs/FORMAT.md).
    """


def record_tobii(
    root: str | Path,
    episode: int,
    eyetracker: Any,
    screen: Any,
    overwrite: bool = False,
    realtime: bool = True,
    on_frame: Callable[[int], None] | None = None,
    **recorder_kw: Any,
) -> Path:
    """Show ``episode`` full screen while recording gaze; write its gaze stream.

    ``on_frame(i)`` runs after frame ``i`` is shown (progress display, tests).
    """
    reader = DatasetReader(root)
    refuse_existing(root, [episode], overwrite)
    config = TobiiLiveConfig()
    refuse_mixed_sources(root, [episode], config)
    frames = reader.load_frames(episode)
    size = screen.get_size()
    rect = fit_rect((frames.shape[2], frames.shape[1]), size)
    norm = (rect[0] / size[0], rect[1] / size[1], rect[2] / size[0], rect[3] / size[1])
    recorder = TobiiRecorder(eyetracker, norm, (frames.shape[2], frames.shape[1]), **recorder_kw)
    with recorder:
        finished = watch_episode(
            frames,
            float(reader.dataset_info.fps),
            screen,
            rect,
            recorder.mark,
            realtime=realtime,
            on_frame=on_frame,
        )
    stream = recorder.to_stream()
    stream.extra["playback_finished"] = finished
    written = write_stream(root, episode, stream)
    config.save(Path(root) / constants.GAZE_DIR / "config.json")
    return written
