"""Human driving with the mouse as gaze, headless: real pygame events posted into the loop.
tests/cli/test_drive_human_x11.py drives the CLI in a real X window."""

from __future__ import annotations

import json

import numpy as np
import pygame
import pytest

from gazedrive.cli import main
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.live.mouse import (
    ORACLE_COLUMNS,
    MouseGazeConfig,
    drive_human,
    mouse_stream,
    record_human_episode,
)
from gazedrive.gaze.live.window import STRIP_PX, HumanView
from gazedrive.gaze.stream import read_stream
from gazedrive.gaze.sync.dataset import SyncConfig, load_sync, sync_dataset
from gazedrive.gaze.synth.config import SynthGazeConfig
from gazedrive.sim.env import CarRacingSimulator

SCALE = 4


def key(kind, code):
    return pygame.event.Event(kind, key=code, mod=0, unicode="", scancode=0)


def scripted_events(script: dict[int, list]):
    """An event source that posts real pygame events at given loop steps, then reads the queue."""
    step = {"n": 0}

    def source() -> list:
        for event in script.get(step["n"], []):
            pygame.event.post(event)
        step["n"] += 1
        return pygame.event.get()

    return source


def paced_clock(step: float = 0.01):
    """A clock that advances 10 ms per reading: the loop reads it twice per frame, so frames
    appear every 20 ms, as when driving in real time at 50 fps."""
    ticks = {"n": 0}

    def now() -> float:
        ticks["n"] += 1
        return 500.0 + ticks["n"] * step

    return now


SCRIPT = {
    0: [key(pygame.KEYDOWN, pygame.K_UP)],
    5: [pygame.event.Event(pygame.MOUSEMOTION, pos=(200, 100), rel=(0, 0), buttons=(0, 0, 0))],
    10: [key(pygame.KEYDOWN, pygame.K_LEFT)],
    20: [key(pygame.KEYUP, pygame.K_LEFT), key(pygame.KEYDOWN, pygame.K_DOWN)],
    25: [
        key(pygame.KEYUP, pygame.K_DOWN),
        key(pygame.KEYUP, pygame.K_UP),
        pygame.event.Event(pygame.MOUSEMOTION, pos=(40, 300), rel=(0, 0), buttons=(0, 0, 0)),
    ],
}


@pytest.fixture
def screen():
    pygame.display.init()  # SDL_VIDEODRIVER=dummy (tests/conftest.py)
    surface = pygame.display.set_mode(HumanView("hood", 96, SCALE).window_size)
    pygame.event.clear()
    yield surface
    pygame.display.quit()


def test_keys_drive_and_the_mouse_is_recorded(screen):
    sim = CarRacingSimulator(max_steps=30)
    try:
        episode, stream = drive_human(
            sim,
            seed=3,
            screen=screen,
            scale=SCALE,
            events=scripted_events(SCRIPT),
            clock=paced_clock(),
            realtime=False,
            camera="top",
        )
    finally:
        sim.close()
    table = episode.table
    assert len(table) == 30 and episode.frames.shape == (30, 96, 96, 3)
    steer, gas, brake = (table[c].to_numpy() for c in ("steer", "gas", "brake"))
    np.testing.assert_array_equal(gas, [1.0] * 25 + [0.0] * 5)
    np.testing.assert_array_equal(steer, [0.0] * 10 + [-1.0] * 10 + [0.0] * 10)
    np.testing.assert_array_equal(
        brake, np.r_[np.zeros(20), np.full(5, 0.8), np.zeros(5)].astype(np.float32)
    )
    # The labels are the human's keys, executed as they are; the oracle's differ.
    np.testing.assert_array_equal(table["exec_steer"], steer)
    assert set(ORACLE_COLUMNS) <= set(table.columns)
    assert not np.array_equal(table["oracle_steer"], steer)
    assert episode.meta["driver"] == "human"
    assert episode.meta["sync_markers"] == {"start": 0.0, "end": 29 / 50}
    # Mouse: window pixel (200, 100) at scale 4 → frame (200.5 / 4, 100.5 / 4).
    assert stream.source == "mouse" and set(stream.markers) == {"start", "end"}
    assert not stream.valid[:5].any()  # one sample per frame before any motion: invalid
    first = np.flatnonzero(stream.valid)[0]
    assert (stream.x[first], stream.y[first]) == (50.125, 25.125)
    assert (stream.x[-1], stream.y[-1]) == (10.125, 75.125)
    # 30 frame samples + 2 motion events, on a clock that only moves forward.
    assert len(stream) == 32 and np.all(np.diff(stream.t) > 0)
    assert stream.markers["start"] <= stream.t[5] <= stream.markers["end"]


def test_escape_ends_the_drive_and_episodes_accumulate(screen, tmp_path):
    out = tmp_path / "human"
    stop = {
        12: [key(pygame.KEYDOWN, pygame.K_ESCAPE)],
        2: [pygame.event.Event(pygame.MOUSEMOTION, pos=(192, 120), rel=(0, 0), buttons=(0, 0, 0))],
    }
    first = record_human_episode(
        out, 1, screen, SCALE, max_steps=50, events=scripted_events(stop), realtime=False
    )
    second = record_human_episode(
        out, 2, screen, SCALE, max_steps=8, events=scripted_events({}), realtime=False
    )
    assert (first, second) == (0, 1)
    reader = DatasetReader(out)
    assert reader.episode_indices() == [0, 1]
    assert len(reader.load_table(0)) == 13 and len(reader.load_table(1)) == 8  # Esc at step 12
    assert read_stream(out, 0).source == "mouse"
    with pytest.raises(GazedriveError, match="episode 1 already exists"):
        record_human_episode(
            out,
            3,
            screen,
            SCALE,
            max_steps=5,
            episode=1,
            events=scripted_events({}),
            realtime=False,
        )
    with pytest.raises(GazedriveError, match="from the hood camera; drive with --camera hood"):
        record_human_episode(out, 3, screen, SCALE, max_steps=5, camera="top")
    # gaze/config.json says the streams are the mouse's; another source's config is refused
    # before anything is driven or written (docs/FORMAT.md: one config for all streams).
    config_path = out / "gaze" / "config.json"
    assert json.loads(config_path.read_text()) == {"config": "MouseGazeConfig"}
    SynthGazeConfig().save(config_path)
    with pytest.raises(GazedriveError, match="hold gaze of another source or settings"):
        record_human_episode(
            out, 3, screen, SCALE, max_steps=5, events=scripted_events({}), realtime=False
        )
    assert DatasetReader(out).episode_indices() == [0, 1]
    MouseGazeConfig().save(config_path)
    # The mouse stream goes through sync like any tracker's: frame gaze = the pointer.
    sync_dataset(out, SyncConfig(), progress=False)
    points = load_sync(out, SyncConfig().config_hash(), 0)
    assert not points["valid"][:2].any() and points["valid"][2:].all()
    np.testing.assert_allclose(points.loc[2:, ["x", "y"]], np.tile([48.125, 30.125], (11, 1)))


def test_stream_times_strictly_increase_before_the_first_frame_and_within_a_poll():
    # Pointer samples read before the first frame appeared (the first poll), and two samples
    # read at one host time: a clamp to the first frame gave them all the frame's time.
    display = [10.0, 10.02, 10.05, 10.06]
    samples = [
        (9.990, 1.0, 1.0, True),
        (9.995, 2.0, 2.0, True),
        (10.0, 3.0, 3.0, True),  # the first frame's own sample
        (10.03, 4.0, 4.0, True),
        (10.03, 5.0, 5.0, True),  # same reading: the newer position wins
        (10.06, 6.0, 6.0, True),
        (10.07, 7.0, 7.0, True),  # after the last frame
    ]
    stream = mouse_stream(samples, display, fps=50.0, scale=4)
    assert np.all(np.diff(stream.t) > 0)
    np.testing.assert_allclose(
        stream.t, [9.990, 9.995, 10.0, 10.0 + 0.02 + 0.02 / 3, 10.06, 10.07], atol=1e-12
    )
    np.testing.assert_array_equal(stream.x, [1, 2, 3, 5, 6, 7])
    assert stream.markers == {"start": 10.0, "end": 10.06}


def test_the_view_maps_window_pixels_to_frame_pixels_and_the_strip_is_not_the_road():
    view = HumanView("hood", 64, 9)
    assert view.window_size == (576, 576 + STRIP_PX)
    assert view.to_frame((0, 0)) == (0.5 / 9, 0.5 / 9)
    assert view.to_frame((575, 287)) == (575.5 / 9, 287.5 / 9)
    assert view.to_frame((100, 576)) is None  # over the speed strip
    with pytest.raises(ValueError, match="top-down camera renders 96"):
        HumanView("top", 64, 6)


def test_the_window_shows_the_recorded_camera_at_display_resolution(screen):
    """Hood: the same camera drawn large, whose block means give back the recorded frame
    (within antialiasing); top: the 96-px frame scaled smoothly, not in 6×6 blocks."""
    hood = HumanView("hood", 48, 8)
    sim = hood.simulator(5)
    try:
        frame = hood.frame(sim, sim.reset(2))
        big = hood.picture(sim, frame)
    finally:
        sim.close()
    assert frame.shape == (48, 48, 3) and big.shape == (384, 384, 3)
    blocks = big.reshape(48, 8, 48, 8, 3).mean((1, 3))
    assert np.abs(blocks - frame).mean() < 2.0
    top = HumanView("top", 96, 6)
    sim = top.simulator(5)
    try:
        frame = top.frame(sim, sim.reset(2))
        big = top.picture(sim, frame)
    finally:
        sim.close()
    assert big.shape == (576, 576, 3)
    blocky = np.repeat(np.repeat(frame, 6, 0), 6, 1)
    assert not np.array_equal(big, blocky)
    assert np.abs(big.reshape(96, 6, 96, 6, 3).mean((1, 3)) - frame).mean() < 6.0


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--camera", "top", "--frame-size", "64"], "top-down camera renders 96×96 only"),
        (["--frame-size", "2000"], "--frame-size must be between 16 and 1024"),
        (["--scale", "100"], "at most 4096"),
    ],
)
def test_drive_human_refuses_bad_views_before_a_window_opens(tmp_path, capsys, extra, message):
    out = tmp_path / "me"
    assert main(["drive", "--human", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not out.exists()
