"""A person drives CarRacing with the arrow keys; the mouse over the window stands in for gaze.

SALICON (Jiang et al. 2015) collected attention with mouse movements instead of an eye
tracker; here the driver keeps the pointer where they look while steering with the keyboard.
The drive is written as a normal episode (same per-frame columns as ``collect``), with one
difference that matters for training: the label columns ``steer``/``gas``/``brake`` (and the
``exec_*`` columns) hold the *human's* action, the one the car executed. The oracle's action
for the same state is kept as ``oracle_steer``/``oracle_gas``/``oracle_brake`` for reference.

Keys as in Gymnasium's CarRacing demo: ←/→ steer −1/+1, ↑ gas 1, ↓ brake 0.8; Esc or closing
the window ends the drive (what was driven is kept). The window shows the drive through the
dataset's camera at display resolution with the speed in a strip below it
(:class:`gazedrive.gaze.live.window.HumanView`); the recorded frames are the dataset's size,
as ``collect`` records them. The mouse is sampled on the host's ``time.perf_counter``
clock: once per displayed frame at the pointer's last position, plus once per event poll
in which the pointer moved (at its newest position: one poll's events share one reading of
the clock); window pixels are mapped to frame pixels, and the pointer outside the view (over
the speed strip, off the window, not yet moved) is invalid. Markers
"start" and "end" are logged when the first and the last frame appear (the episode's
``sync_markers`` hold the sim times of the same frames), and samples are re-timed between
the frames' display times (:func:`gazedrive.gaze.live.mouse.mouse_stream`) so a frame rate that dips below 50 fps does not
bend the clock.

With an eye tracker (``drive --human --tobii``: a :class:`~gazedrive.gaze.live.tobii.TobiiRecorder`
passed as ``tracker``) the tracker's samples are the gaze instead of the pointer: the
recorder is subscribed for the drive, "start" is marked on the tracker's clock when the first
frame appears and "end" when the last one does, and the stream is the tracker's (source
"tobii"), written as ``gaze record-tobii`` writes one.

The loop takes its events from a callable (``pygame.event.get`` by default), so tests drive
it headless with ``SDL_VIDEODRIVER=dummy`` by posting real pygame events.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gazedrive import constants
from gazedrive.config import StageConfig
from gazedrive.data.episode import Episode
from gazedrive.errors import GazedriveError
from gazedrive.gaze.live.window import HumanView
from gazedrive.gaze.stream import GazeStream
from gazedrive.sim.cameras import make_camera
from gazedrive.sim.oracles import Oracle, make_oracle
from gazedrive.sim.recorder import EpisodeRecorder

if TYPE_CHECKING:  # annotations only: the Tobii recorder is imported where one is used
    from gazedrive.gaze.live.tobii import TobiiRecorder

ORACLE_COLUMNS = constants.ORACLE_ACTION_COLUMNS


@dataclass(frozen=True)
class MouseGazeConfig(StageConfig):
    """``gaze/config.json`` of a dataset whose gaze is the mouse of people driving it.

    The pointer needs no settings to become frame pixels (the window maps it exactly), so
    the file says only the source; it still keeps a dataset from mixing mouse streams with
    synthetic or imported ones under one config (docs/FORMAT.md's one-config rule).
    """


BRAKE = 0.8
WINDOW_TITLE = "gazedrive: arrows drive, mouse shows where you look, Esc stops"


def open_window(size: tuple[int, int], fullscreen: bool = False, headless: bool = False):
    """A pygame window a person can see (gazedrive.sim.env defaults SDL to the dummy driver)."""
    if not headless and os.environ.get("SDL_VIDEODRIVER") == "dummy":
        del os.environ["SDL_VIDEODRIVER"]
    import pygame

    try:
        pygame.display.init()
        driver = pygame.display.get_driver()
        if not headless and driver in ("dummy", "offscreen"):
            raise pygame.error(f"SDL found only the {driver!r} video driver")
        screen = pygame.display.set_mode(size, pygame.FULLSCREEN if fullscreen else 0)
        # After set_mode: a caption set before the window exists does not reach X11.
        pygame.display.set_caption(WINDOW_TITLE)
        return screen
    except pygame.error as exc:
        pygame.display.quit()
        raise GazedriveError(
            f"cannot open a window to drive in ({exc}); this needs a display"
        ) from exc


@dataclass
class KeyboardMouse:
    """Driving keys and pointer position, updated from pygame events."""

    to_frame: Callable[[tuple[float, float]], tuple[float, float] | None]  # window → frame px
    left: bool = False
    right: bool = False
    gas: bool = False
    brake: bool = False
    pointer: tuple[float, float] | None = None  # frame pixels; None when outside / unknown
    quit: bool = False

    def __post_init__(self) -> None:
        self.samples: list[tuple[float, float, float, bool]] = []

    def handle(self, events: list, now: float) -> None:
        import pygame

        keys = {
            pygame.K_LEFT: "left",
            pygame.K_RIGHT: "right",
            pygame.K_UP: "gas",
            pygame.K_DOWN: "brake",
        }
        moved = False
        for e in events:
            if e.type == pygame.QUIT or (e.type == pygame.KEYDOWN and e.key == pygame.K_ESCAPE):
                self.quit = True
            elif e.type in (pygame.KEYDOWN, pygame.KEYUP) and e.key in keys:
                setattr(self, keys[e.key], e.type == pygame.KEYDOWN)
            elif e.type == pygame.MOUSEMOTION:
                self.pointer, moved = self.to_frame(e.pos), True
            elif e.type == pygame.WINDOWLEAVE:
                self.pointer, moved = None, True
        if moved:  # the events of one poll carry no times of their own: one sample, the newest
            self.sample(now)

    def sample(self, now: float) -> None:
        p = self.pointer
        self.samples.append((now, *(p if p else (np.nan, np.nan)), p is not None))

    @property
    def action(self) -> np.ndarray:
        steer = (1.0 if self.right else 0.0) - (1.0 if self.left else 0.0)
        return np.array([steer, 1.0 if self.gas else 0.0, BRAKE if self.brake else 0.0], np.float32)


def drive_human(
    sim,
    seed: int,
    screen=None,
    scale: int = 6,
    events: Callable[[], list] | None = None,
    clock: Callable[[], float] = time.perf_counter,
    realtime: bool = True,
    camera: str = "hood",
    frame_size: int = 96,
    tracker: TobiiRecorder | None = None,
    on_first_frame: Callable[[], None] | None = None,
) -> tuple[Episode, GazeStream]:
    """One human drive on track ``seed`` through ``camera``: the episode (frames
    ``frame_size`` square) and its gaze stream (frame pixels): the mouse's, or the eye
    tracker's where ``tracker`` is given. ``screen`` (a pygame display of
    :attr:`HumanView.window_size`, or None) shows the view ``scale`` window pixels per frame
    pixel; ``on_first_frame`` is called once the first frame is shown (the track is built
    and the drive's clock runs)."""
    import pygame

    view = HumanView(camera, frame_size, scale)
    frame = view.frame(sim, sim.reset(seed))
    track = sim.track()
    inputs = KeyboardMouse(view.to_frame)
    recorder = EpisodeRecorder(ORACLE_COLUMNS)
    with tracker if tracker is not None else contextlib.nullcontext():
        display, lap = _drive_loop(
            sim,
            view,
            frame,
            screen,
            inputs,
            make_oracle(track),
            recorder,
            events or pygame.event.get,
            clock,
            realtime,
            tracker,
            on_first_frame,
        )
    tiles = sim.tiles_visited() if hasattr(sim, "tiles_visited") else 0
    episode = recorder.episode(
        track,
        seed,
        lap,
        tiles,
        camera,
        sim.fps,
        hud_rows=make_camera(camera, frame_size).hud_rows,
        driver="human",
        labels="steer/gas/brake = the human's keyboard action; oracle_* = the oracle's, "
        "for reference",
    )
    if tracker is None:
        stream = mouse_stream(inputs.samples, display, sim.fps, scale)
    else:
        stream = tracker.to_stream()
        stream.extra["driven_live"] = True  # not a replay (gaze record-tobii's)
    stream.extra.update(view_size=view.view_size, frame_size=frame_size)
    return episode, stream


def _drive_loop(
    sim,
    view: HumanView,
    frame: np.ndarray,
    screen,
    inputs: KeyboardMouse,
    oracle: Oracle,
    recorder: EpisodeRecorder,
    events: Callable[[], list],
    clock: Callable[[], float],
    realtime: bool,
    tracker: TobiiRecorder | None = None,
    on_first_frame: Callable[[], None] | None = None,
) -> tuple[list[float], bool]:
    """Drive until the episode ends or the human quits, recording every step (the human's
    action, the oracle's for reference); returns the display times and whether a lap ended.
    A ``tracker`` gets "start" at the first frame shown and "end" at every later one (the
    last frame's is the one kept)."""
    import pygame

    ticker = pygame.time.Clock()
    display: list[float] = []
    while True:
        inputs.handle(events(), clock())
        car = sim.car_state()
        if screen is not None:
            view.show(screen, sim, frame, car.speed)
        shown = clock()
        if tracker is not None:
            tracker.mark("end" if display else "start")
        display.append(shown)
        if len(display) == 1 and on_first_frame is not None:
            on_first_frame()
        inputs.sample(shown)
        decision = oracle.act(car)
        action = inputs.action
        recorder.record(
            frame, sim.sim_time, action, action, car, decision.target, sim.zoom, decision.action
        )
        result = sim.step(action)
        recorder.reward(result.reward)
        frame = view.frame(sim, result.frame)
        if result.terminated or result.truncated or inputs.quit:
            return display, result.lap_finished
        if realtime:
            ticker.tick(sim.fps)


def record_human_episode(
    out: Path,
    seed: int,
    screen,
    scale: int,
    max_steps: int,
    episode: int | None = None,
    camera: str = "hood",
    frame_size: int = 96,
    tracker: TobiiRecorder | None = None,
    **loop_kw,
) -> int:
    """Drive once through ``camera`` and add the episode (and its gaze stream: the mouse's,
    or ``tracker``'s) to dataset ``out``, whose info.json is written as ``collect`` writes it."""
    from gazedrive.data.folders import episode_indices_in
    from gazedrive.data.info import DatasetInfo
    from gazedrive.data.writer import DatasetWriter, rebuild_index, write_episode
    from gazedrive.gaze.stream import refuse_existing, refuse_mixed_sources, write_stream
    from gazedrive.sim.collect import simulator_info

    out = Path(out)
    info = out / constants.META_DIR / constants.INFO_FILE
    if out.exists() and any(out.iterdir()) and not info.is_file():
        raise GazedriveError(f"{out}: exists and is not a gazedrive dataset")
    gaze = "mouse" if tracker is None else "tobii"
    wanted = simulator_info(camera, frame_size, drive={"driver": "human", "gaze": gaze})
    if info.is_file():
        have = DatasetInfo.read(out)
        if (have.camera, have.frame_shape) != (wanted.camera, wanted.frame_shape):
            raise GazedriveError(
                f"{out}: its frames are {have.width}×{have.height} from the {have.camera} "
                f"camera; drive with --camera {have.camera} --frame-size {have.width} "
                "or choose another --out"
            )
    done = episode_indices_in(out / constants.DATA_DIR, ".parquet")
    index = (done[-1] + 1 if done else 0) if episode is None else episode
    if index in done:
        raise GazedriveError(f"{out}: episode {index} already exists; choose another --episode")
    refuse_existing(out, [index], overwrite=False)
    if tracker is None:
        gaze_config: StageConfig = MouseGazeConfig()
    else:
        from gazedrive.gaze.live.tobii import TobiiLiveConfig

        gaze_config = TobiiLiveConfig()
    refuse_mixed_sources(out, [index], gaze_config)
    sim = HumanView(camera, frame_size, scale).simulator(max_steps)
    try:
        ep, stream = drive_human(
            sim,
            seed,
            screen,
            scale,
            camera=camera,
            frame_size=frame_size,
            tracker=tracker,
            **loop_kw,
        )
    finally:
        sim.close()
    if not info.is_file():
        DatasetWriter(out, wanted)
    write_stream(out, index, stream)  # the data file, written next, is the episode's commit point
    write_episode(out, index, ep)
    rebuild_index(out)
    gaze_config.save(out / constants.GAZE_DIR / "config.json")
    return index


# The stream: pointer samples on the host clock → the raw gaze stream `sync` reads (no pygame
# involved, so it is tested on made-up samples).


def mouse_stream(
    samples: list[tuple[float, float, float, bool]],
    display: list[float],
    fps: float,
    scale: float,
) -> GazeStream:
    """The pointer samples ``(host time, x, y, valid)`` in frame pixels (``scale`` window
    pixels per frame pixel), re-timed against the moments the frames appeared.

    Frame k appeared at host time ``display[k]`` and shows sim time k / fps. The window may
    fall below 50 fps now and then, so host time is not a linear function of sim time; each
    sample is placed on the "display clock" ``display[0] + sim(t)`` with sim(t) interpolated
    between the frames around it. The markers "start" and "end" (first and last frame shown)
    are then exact, and sync's linear fit holds whatever the frame rate did. Samples before
    the first frame or after the last one run on the host clock from there (slope 1): a
    clamp would give them all the first (last) frame's time.

    Timestamps strictly increase: samples are ordered by host time, and of samples read at
    the same time only the last (the pointer's newest position) is kept.
    """
    s = np.array(samples, dtype=np.float64).reshape(-1, 4)
    shown = np.asarray(display, dtype=np.float64)
    if len(shown) == 0 or np.any(np.diff(shown) <= 0):
        raise ValueError("display times must be given and strictly increase, one per frame")
    s = s[np.argsort(s[:, 0], kind="stable")]
    sim = np.arange(len(shown)) / fps
    t = shown[0] + retime(s[:, 0], shown, sim)
    newest = np.r_[np.diff(t) > 0, True] if len(t) else np.ones(0, bool)  # last of equal times
    s, t = s[newest], t[newest]
    duration = t[-1] - t[0] if len(t) > 1 else 0.0
    return GazeStream(
        t=t,
        x=s[:, 1],
        y=s[:, 2],
        valid=s[:, 3] > 0,
        source="mouse",
        rate_hz=(len(t) - 1) / duration if duration > 0 else fps,
        markers={"start": float(shown[0]), "end": float(shown[0] + sim[-1])},
        extra={
            "clock": "time.perf_counter of the driving process, re-timed to the frames",
            "scale": scale,
            "display_times_s": shown.tolist(),
        },
    )


def retime(host: np.ndarray, shown: np.ndarray, sim: np.ndarray) -> np.ndarray:
    """Sim time of host times: piecewise linear through (shown[k], sim[k]), continued with
    slope 1 before the first and after the last frame. Strictly increasing in ``host``."""
    inside = np.interp(host, shown, sim)
    before, after = host < shown[0], host > shown[-1]
    return np.where(
        before, sim[0] + (host - shown[0]), np.where(after, sim[-1] + (host - shown[-1]), inside)
    )
