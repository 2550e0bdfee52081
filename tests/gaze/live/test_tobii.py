"""Tobii Pro recorder against an object with the SDK's interface (no tracker exists here)."""

from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest

from fixtures.datasets import copy_dataset
from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.screen import fit_rect
from gazedrive.gaze.live.tobii import TobiiRecorder, load_sdk, record_tobii
from gazedrive.gaze.stream import read_stream
from gazedrive.gaze.sync.dataset import SyncConfig, load_sync, sync_dataset

GAZE = "eyetracker_gaze_data"
NAN = (math.nan, math.nan)


class SdkShapedTracker:
    """The one allowed stand-in: subscribe_to / unsubscribe_from and SDK-keyed dictionaries."""

    def __init__(self) -> None:
        self.callbacks: dict = {}
        self.now_us = 1_000_000_000

    def subscribe_to(self, stream, callback, as_dictionary=False):
        assert as_dictionary is True  # the recorder asks for dictionaries
        self.callbacks[stream] = callback

    def unsubscribe_from(self, stream, callback=None):
        del self.callbacks[stream]

    def emit(self, left, right, left_ok=1, right_ok=1, dt_us=16_667, at_us=None) -> None:
        self.now_us += dt_us if at_us is None else 0
        stamp = self.now_us if at_us is None else int(at_us)
        self.callbacks[GAZE](
            {
                "device_time_stamp": stamp - 123_456,
                "system_time_stamp": stamp,
                "left_gaze_point_on_display_area": left,
                "left_gaze_point_validity": left_ok,
                "right_gaze_point_on_display_area": right,
                "right_gaze_point_validity": right_ok,
            }
        )

    def clock(self) -> int:
        return self.now_us


def test_recorder_averages_valid_eyes_and_maps_the_display_to_frame_pixels():
    tracker = SdkShapedTracker()
    # Frame shown in the display's middle half: left/top 0.25, width/height 0.5; 96 px.
    rec = TobiiRecorder(
        tracker, (0.25, 0.25, 0.5, 0.5), (96, 96), stream_id=GAZE, clock=tracker.clock
    )
    with rec:
        assert GAZE in tracker.callbacks
        rec.mark("start")
        tracker.emit((0.5, 0.5), (0.5, 0.5))  # both eyes at the display centre
        tracker.emit((0.30, 0.40), (0.40, 0.40))  # mean (0.35, 0.40)
        tracker.emit((0.30, 0.40), NAN, right_ok=0)  # left eye only
        tracker.emit(NAN, NAN, left_ok=0, right_ok=0)  # blink
        tracker.emit((0.6, 0.6), (0.7, 0.7), left_ok=0)  # right eye only: (0.7, 0.7)
        rec.mark("end")
    assert tracker.callbacks == {}  # unsubscribed on exit
    s = rec.to_stream()
    # x = (nx - 0.25) / 0.5 · 96: 0.5 → 48; 0.35 → 19.2; 0.30 → 9.6; 0.7 → 86.4
    np.testing.assert_allclose(s.x, [48.0, 19.2, 9.6, np.nan, 86.4], rtol=1e-6)
    # y: 0.5 → 48; 0.40 → 28.8; 0.7 → 86.4
    np.testing.assert_allclose(s.y, [48.0, 28.8, 28.8, np.nan, 86.4], rtol=1e-6)
    np.testing.assert_array_equal(s.valid, [True, True, True, False, True])
    np.testing.assert_allclose(s.t - 1000.0, np.arange(1, 6) * 0.016667, atol=1e-9)
    assert s.markers == {"start": 1000.0, "end": 1000.083335} and s.source == "tobii"
    assert s.rate_hz == pytest.approx(60.0, rel=1e-3)


def test_no_samples_and_missing_sdk_are_clear_errors():
    tracker = SdkShapedTracker()
    rec = TobiiRecorder(tracker, (0, 0, 1, 1), (96, 96), stream_id=GAZE, clock=tracker.clock)
    with pytest.raises(GazedriveError, match="no gaze samples"):
        rec.to_stream()
    if importlib.util.find_spec("tobii_research") is None:
        with pytest.raises(GazedriveError, match=r"pip install 'gazedrive\[tobii\]'"):
            load_sdk()
        with pytest.raises(GazedriveError, match="not installed"):
            TobiiRecorder(tracker, (0, 0, 1, 1), (96, 96))  # no stream id: needs the SDK


def test_record_tobii_plays_an_episode_and_its_gaze_syncs(tiny_dataset, tmp_path):
    pygame = pytest.importorskip("pygame")
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    pygame.display.init()
    screen = pygame.display.set_mode((1280, 800))  # SDL dummy driver (tests/conftest.py)
    assert fit_rect((96, 96), (1280, 800)) == (256, 16, 768, 768)  # 8x, centred
    tracker = SdkShapedTracker()
    # Look at frame pixel (24, 72) throughout: display (256 + 24·8, 16 + 72·8) / (1280, 800).
    point = ((256 + 24 * 8) / 1280, (16 + 72 * 8) / 800)

    start = tracker.now_us

    def frame_shown(i: int) -> None:
        # While frame i is on screen (20 ms at 50 fps) the tracker delivers 1 or 2 samples,
        # 60 Hz on average; then the clock moves on to the next frame.
        n = 2 if i % 5 == 4 else 1
        for k in range(n):
            tracker.emit(point, point, at_us=start + i * 20_000 + (k + 0.5) * 20_000 / n)
        tracker.now_us = start + (i + 1) * 20_000

    try:
        path = record_tobii(
            root,
            1,
            tracker,
            screen,
            realtime=False,
            on_frame=frame_shown,
            stream_id=GAZE,
            clock=tracker.clock,
        )
    finally:
        pygame.display.quit()
    stream = read_stream(root, 1)
    assert path.name == "ep_000001.parquet" and stream.source == "tobii"
    assert set(stream.markers) == {"start", "end"} and stream.extra["playback_finished"]
    assert json.loads((root / "gaze" / "config.json").read_text())["config"] == "TobiiLiveConfig"
    sync_dataset(root, SyncConfig(), progress=False)
    points = load_sync(root, SyncConfig().config_hash(), 1)
    # Frame 0 appears with the start marker, before any sample; every later frame has gaze.
    assert not points["valid"][0] and points["valid"][1:].all()
    np.testing.assert_allclose(
        points.loc[1:, ["x", "y"]], np.tile([24.0, 72.0], (149, 1)), atol=1e-3
    )


def test_a_person_drives_while_the_tracker_records(tmp_path):
    """drive --human --tobii without the device: the loop runs the real simulator and real
    pygame; the SDK-shaped tracker delivers one sample per displayed frame (as the SDK's
    thread would, at 50 Hz here), looking at one point of the view and then another."""
    import pygame

    from gazedrive.data.reader import DatasetReader
    from gazedrive.gaze.live.mouse import record_human_episode
    from gazedrive.gaze.live.window import HumanView

    size, scale = 96, 4
    view = HumanView("hood", size, scale)
    display = (1280, 800)  # the full-screen window; the view at its top-left corner
    rect = view.rect_on_display(display)
    assert rect == (0.0, 0.0, 384 / 1280, 384 / 800)
    tracker = SdkShapedTracker()
    recorder = TobiiRecorder(tracker, rect, (size, size), stream_id=GAZE, clock=tracker.clock)
    # Display point (0.15, 0.24) is frame pixel (0.15 · 1280 / 4, 0.24 · 800 / 4) = (48, 48).
    look = [(0.15, 0.24)] * 20 + [(0.05, 0.12)] * 20  # then (16, 24)
    shown = {"n": 0}

    def events() -> list:
        point = look[min(shown["n"], len(look) - 1)]
        tracker.emit(point, point, dt_us=20_000)  # a sample, then the frame is shown
        shown["n"] += 1
        return pygame.event.get()

    pygame.display.init()
    try:
        screen = pygame.display.set_mode(view.window_size)
        out = tmp_path / "me"
        index = record_human_episode(
            out, 2, screen, scale, max_steps=40, tracker=recorder, events=events, realtime=False
        )
        assert tracker.callbacks == {}  # unsubscribed when the drive ended
        with pytest.raises(GazedriveError, match="hold gaze of another source"):
            record_human_episode(out, 3, screen, scale, max_steps=5, events=pygame.event.get)
    finally:
        pygame.display.quit()
    stream = read_stream(out, index)
    assert stream.source == "tobii" and stream.extra["driven_live"] is True
    assert len(stream) == 40 and set(stream.markers) == {"start", "end"}
    # "start" at the first frame (after its sample), "end" at the last: 39 frames later.
    assert stream.markers["end"] - stream.markers["start"] == pytest.approx(39 * 0.02)
    assert json.loads((out / "gaze" / "config.json").read_text())["config"] == "TobiiLiveConfig"
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["drive"] == {"driver": "human", "gaze": "tobii"}
    # Synced onto the frames: the first 20 frames see (48, 48), the last 20 (16, 24).
    sync_dataset(out, SyncConfig(), progress=False)
    points = load_sync(out, SyncConfig().config_hash(), index)
    assert len(points) == len(DatasetReader(out).load_table(index)) == 40
    np.testing.assert_allclose(points[["x", "y"]].to_numpy()[2:19], [[48.0, 48.0]] * 17, atol=1e-3)
    np.testing.assert_allclose(points[["x", "y"]].to_numpy()[-1], [16.0, 24.0], atol=1e-3)
