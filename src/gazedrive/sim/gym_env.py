"""CarRacing through gazedrive's cameras as a standard Gymnasium environment.

``gymnasium.make("gazedrive/CarRacingHood-v0")`` (first-person hood frames, any square size
via ``frame_size``) and ``gazedrive/CarRacingTop-v0`` (CarRacing's 96×96 chase view) after
``import gazedrive`` build :class:`CarRacingCameraEnv`; both are registered with a string
entry point (:func:`gazedrive.gaze.synth.online.make_env`), so nothing here is imported until an
env is made (see ``gazedrive/__init__.py``).

The env is built from the parts recording uses — :class:`CarRacingSimulator` (the opening
zoom skipped) and :class:`CameraView` — so an agent trained here sees exactly the frames
``gazedrive collect`` records. Observations are learning inputs: the top view's HUD rows,
which show the action itself, are zeroed as :func:`mask_hud` does everywhere else;
``render()`` returns the frame as rendered (HUD included). ``reset(seed=s)`` drives track
seed ``s``: the same track as ``CarRacing-v3`` reset with ``s`` and as a collected episode
whose metadata says ``seed: s``.

With ``synthetic_gaze=True`` the registered env is wrapped in
:class:`gazedrive.gaze.synth.online.SyntheticGazeInfo`, whose info dict also carries where the
synthetic driver looks in the frame; the gaze model lives in the gaze layer, above this one,
and reads the car through :meth:`CarRacingCameraEnv.car_state`, ``zoom`` and ``sim_time``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gazedrive.data.hud import mask_hud
from gazedrive.sim.base import Camera, CarState
from gazedrive.sim.cameras import CameraView, make_camera
from gazedrive.sim.env import FPS
from gazedrive.sim.hood_render import DEFAULT_RASTER
from gazedrive.sim.shifts import Shift

# Far above anything the car reaches (the oracle's laps peak below 100 units/s); a finite
# bound keeps the space well defined for normalising wrappers and the checker quiet.
MAX_SPEED = 1000.0
# The registered TimeLimit ends episodes; the simulator's own limit only has to be out of
# the way, so an unwrapped env behaves like any unwrapped Gymnasium env.
_NO_LIMIT = 2**31 - 1


class CarRacingCameraEnv(gym.Env[dict, np.ndarray]):
    """CarRacing-v3 seen through a gazedrive camera; observations ``{"frame", "speed"}``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}  # noqa: RUF012 (Gymnasium API)

    def __init__(
        self,
        camera: str = "hood",
        frame_size: int = 96,
        render_mode: str | None = None,
        max_steps: int | None = None,
        raster: str = DEFAULT_RASTER,
        shift: tuple[str, ...] = (),
    ) -> None:
        if max_steps is not None and max_steps <= 0:
            raise ValueError(f"max_steps must be a positive number of steps, got {max_steps}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        # Checks camera and frame_size; ``raster``: the hood renderer's (the same frames);
        # ``shift``: the visual shifts of gazedrive.sim.shifts the frames are drawn under.
        self.view = CameraView(camera, frame_size, raster, tuple(shift))
        self.camera: Camera = make_camera(camera, frame_size)
        self.render_mode = render_mode
        self._hud_rows = self.camera.hud_rows
        # max_steps truncates episodes here, for users (the closed loop) that drive the env
        # unwrapped; the registered envs leave it to their TimeLimit.
        self._sim = self.view.simulator(max_steps or _NO_LIMIT)
        self.observation_space = spaces.Dict(
            {
                "frame": spaces.Box(0, 255, (frame_size, frame_size, 3), np.uint8),
                "speed": spaces.Box(0.0, MAX_SPEED, (1,), np.float32),
            }
        )
        self.action_space = spaces.Box(
            np.array([-1.0, 0.0, 0.0], np.float32), np.array([1.0, 1.0, 1.0], np.float32)
        )
        self._frame: np.ndarray | None = None
        self._track = np.zeros((0, 4))
        self._track_seed = 0
        self._closed = False
        # False: steps leave the frame as it was (the hood camera draws nothing) — for a
        # drive whose policy never looks at it, such as the oracle's reference row, where
        # drawing was most of a step's cost. Reset always draws.
        self.draw_frames = True

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict, dict[str, Any]]:
        super().reset(seed=seed)
        # Without a seed the next track comes from the env's own generator, so a seeded
        # reset followed by unseeded ones replays the same sequence of tracks.
        self._track_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31))
        self._frame = self.view.frame(self._sim, self._sim.reset(self._track_seed))
        self._track = self._sim.track()
        return self._observation(), self._info(lap_finished=False)

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict[str, Any]]:
        if self._frame is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        result = self._sim.step(action)  # refuses anything but 3 finite numbers
        if self.draw_frames or result.frame is not None:
            self._frame = self.view.frame(self._sim, result.frame)
        info = self._info(lap_finished=result.lap_finished)
        return self._observation(), result.reward, result.terminated, result.truncated, info

    def set_shift(self, shift: tuple[str, ...]) -> None:
        """Draw every frame under the named visual shifts (:mod:`gazedrive.sim.shifts`);
        before the first reset only (a world shift changes the env's colours for good)."""
        if self._frame is not None:
            raise RuntimeError("set_shift() must come before the first reset()")
        self.view.shift = Shift(shift) if shift else None
        self._sim.shift = self.view.shift

    @property
    def shift(self) -> tuple[str, ...]:
        """The visual shifts the frames are drawn under (() for none)."""
        return () if self.view.shift is None else self.view.shift.names

    @property
    def track(self) -> np.ndarray:
        """The current track's centre line, (N, 4): alpha, beta, x, y in driving order."""
        return self._track.copy()

    @property
    def frame(self) -> np.ndarray:
        """The latest frame as rendered (HUD included: what a recording keeps), read-only."""
        if self._frame is None:
            raise gym.error.ResetNeeded("call reset() before reading the frame")
        view = self._frame.view()
        view.flags.writeable = False
        return view

    def tiles_visited(self) -> int:
        """Road tiles the car has touched this episode."""
        return self._sim.tiles_visited()

    def car_state(self) -> CarState:
        """The car's pose and speed now."""
        return self._sim.car_state()

    @property
    def zoom(self) -> float:
        """The top-down view's zoom now (CarRacing's; the hood camera ignores it)."""
        return self._sim.zoom

    @property
    def sim_time(self) -> float:
        """Seconds of simulation since the episode's first frame."""
        return self._sim.sim_time

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._frame is None:
            return None
        return self._frame.copy()

    def close(self) -> None:
        if not self._closed:  # Gymnasium allows close() twice
            self._sim.close()
            self._closed = True

    def _observation(self) -> dict[str, np.ndarray]:
        speed = min(self._sim.car_state().speed, MAX_SPEED)
        return {
            "frame": mask_hud(self._frame, self._hud_rows),  # a copy: never shared with us
            "speed": np.array([speed], np.float32),
        }

    def _info(self, lap_finished: bool) -> dict[str, Any]:
        car = self._sim.car_state()
        return {
            "x": car.x,
            "y": car.y,
            "heading": car.heading,
            "speed": car.speed,
            "sim_time": self._sim.sim_time,
            "track_seed": self._track_seed,
            "lap_finished": bool(lap_finished),
            "tiles_visited": self._sim.tiles_visited(),
            "track_tiles": len(self._track),
            **({"shift": self.shift} if self.view.shift is not None else {}),
        }


def camera_env(camera: str = "hood", frame_size: int = 96, max_steps: int | None = None) -> gym.Env:
    """The bare camera env, truncating at ``max_steps`` (the closed loop's default env)."""
    return CarRacingCameraEnv(camera, frame_size, max_steps=max_steps)
