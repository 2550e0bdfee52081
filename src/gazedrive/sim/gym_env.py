"""CarRacing through gazedrive's cameras as a standard Gymnasium environment.

``gymnasium.make("gazedrive/CarRacingHood-v0")`` (first-person hood frames, any square size
via ``frame_size``) and ``gazedrive/CarRacingTop-v0`` (CarRacing's 96×96 chase view) after
``import gazedrive``; both are registered with a string entry point to this module, so
nothing here is imported until an env is made (see ``gazedrive/__init__.py``).

The env is built from the parts recording uses — :class:`CarRacingSimulator` (the opening
zoom skipped) and :class:`CameraView` — so an agent trained here sees exactly the frames
``gazedrive collect`` records. Observations are learning inputs: the top view's HUD rows,
which show the action itself, are zeroed as :func:`mask_hud` does everywhere else;
``render()`` returns the frame as rendered (HUD included). ``reset(seed=s)`` drives track
seed ``s``: the same track as ``CarRacing-v3`` reset with ``s`` and as a collected episode
whose metadata says ``seed: s``.

With ``synthetic_gaze=True`` the info dict carries where the synthetic driver looks in the
frame (:mod:`gazedrive.gaze.synthetic`'s fixation model, run one frame at a time): the
point of regard itself, without the tracker's noise, blinks or clock, which belong to a
recording, not to the eye.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gazedrive import constants as K
from gazedrive.sim.base import Camera, CarState
from gazedrive.sim.env import FPS, CarRacingSimulator, mask_hud
from gazedrive.sim.view import CameraView, make_camera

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
        synthetic_gaze: bool = False,
        gaze_config: dict[str, Any] | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.view = CameraView(camera, frame_size)  # checks camera and frame_size
        self.camera: Camera = make_camera(camera, frame_size)
        self.render_mode = render_mode
        self._hud_rows = self.camera.hud_rows
        self._sim = CarRacingSimulator(max_steps=_NO_LIMIT)
        self.observation_space = spaces.Dict(
            {
                "frame": spaces.Box(0, 255, (frame_size, frame_size, 3), np.uint8),
                "speed": spaces.Box(0.0, MAX_SPEED, (1,), np.float32),
            }
        )
        self.action_space = spaces.Box(
            np.array([-1.0, 0.0, 0.0], np.float32), np.array([1.0, 1.0, 1.0], np.float32)
        )
        self._gaze_config = _gaze_config(gaze_config) if synthetic_gaze else None
        self._gaze: OnlineSyntheticGaze | None = None
        self._frame: np.ndarray | None = None
        self._track = np.zeros((0, 4))
        self._track_seed = 0
        self._closed = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict, dict[str, Any]]:
        super().reset(seed=seed)
        # Without a seed the next track comes from the env's own generator, so a seeded
        # reset followed by unseeded ones replays the same sequence of tracks.
        self._track_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31))
        self._frame = self.view.frame(self._sim, self._sim.reset(self._track_seed))
        self._track = self._sim.track()
        if self._gaze_config is not None:
            rng = np.random.default_rng(self.np_random.integers(2**63))
            self._gaze = OnlineSyntheticGaze(self._track, self.camera, self._gaze_config, rng)
        return self._observation(), self._info(lap_finished=False)

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict[str, Any]]:
        if self._frame is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        result = self._sim.step(action)  # refuses anything but 3 finite numbers
        self._frame = self.view.frame(self._sim, result.frame)
        info = self._info(lap_finished=result.lap_finished)
        return self._observation(), result.reward, result.terminated, result.truncated, info

    @property
    def track(self) -> np.ndarray:
        """The current track's centre line, (N, 4): alpha, beta, x, y in driving order."""
        return self._track.copy()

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
        info: dict[str, Any] = {
            "x": car.x,
            "y": car.y,
            "heading": car.heading,
            "speed": car.speed,
            "sim_time": self._sim.sim_time,
            "track_seed": self._track_seed,
            "lap_finished": bool(lap_finished),
            "tiles_visited": self._sim.tiles_visited(),
            "track_tiles": len(self._track),
        }
        if self._gaze is not None:
            point, kind = self._gaze.point(car, self._sim.zoom, self._sim.sim_time)
            # Off the road the road ahead can leave the picture; like sync's output, a point
            # outside the frame (or behind the hood camera) is no gaze: NaN, valid False.
            valid = bool(np.all(np.isfinite(point)) and self.camera.in_view(point))
            info["gaze"] = point if valid else np.full(2, np.nan, np.float32)
            info["gaze_valid"], info["gaze_kind"] = valid, kind
        return info


def _gaze_config(values: dict[str, Any] | None):
    # Imported here: the gaze layer sits above sim/, and only gaze-enabled envs need it.
    from gazedrive.gaze.synthetic import SynthGazeConfig

    if isinstance(values, SynthGazeConfig):
        return values
    return SynthGazeConfig(**(values or {}))


class OnlineSyntheticGaze:
    """The synthetic gaze model of :mod:`gazedrive.gaze.synthetic`, one frame at a time.

    The offline model draws fixations over a recorded episode; here each fixation is drawn
    by the same code (``gazedrive.gaze.synthetic._draw_fixations``) from the road as it is
    when the previous one ends, and the road point it holds is re-projected every frame
    (:meth:`gazedrive.gaze.road_view.RoadView.target`). Between fixations the eye moves by
    a main-sequence saccade with the model's minimum-jerk profile. One instance per episode.
    """

    def __init__(self, track: np.ndarray, camera: Camera, config: Any, rng: np.random.Generator):
        self.track, self.camera, self.config, self.rng = track, camera, config, rng
        # saccade start, fixation start, fixation end (sim seconds), kind code, distance
        self._fixation: tuple[float, float, float, int, float] | None = None
        self._saccade_from: np.ndarray | None = None
        self._last: np.ndarray | None = None

    def point(self, car: CarState, zoom: float, t: float) -> tuple[np.ndarray, str]:
        """Pixel (col, row) the eye is on at sim time ``t``, and the fixation kind."""
        import pandas as pd

        from gazedrive.gaze.road_view import KINDS, RoadView
        from gazedrive.gaze.synthetic import _draw_fixations, _min_jerk

        pose = {"x": [car.x], "y": [car.y], "heading": [car.heading], "speed": [car.speed]}
        table = pd.DataFrame({**pose, K.ZOOM: [zoom]})
        view = RoadView(table, self.track, self.camera, self.config)
        if self._fixation is None or t >= self._fixation[2]:
            self._draw(view, t, _draw_fixations)
        began, start, _, kind, distance = self._fixation
        point = view.target(kind, distance, 0)
        if t < start and self._saccade_from is not None:
            tau = np.clip((t - began) / (start - began), 0.0, 1.0)
            point = self._saccade_from + _min_jerk(tau) * (point - self._saccade_from)
        self._last = np.asarray(point, np.float64) if np.all(np.isfinite(point)) else None
        return np.asarray(point, np.float32), KINDS[kind]

    def _draw(self, view: Any, t: float, draw_fixations: Any) -> None:
        # One fixation over [t, t+ε]: the offline model's choice of kind, distance, duration.
        row = draw_fixations(view, lambda _t: 0, t, t + 1e-9, self.config, self.rng).iloc[0]
        kind, distance = int(row["kind"]), float(row["distance"])
        saccade = 0.0
        if self._last is not None:  # saccadic main sequence, as the offline model: 21 + 2.2·A ms
            target = view.target(kind, distance, 0)
            amplitude = float(np.linalg.norm(target - self._last)) / self.config.px_per_degree
            saccade = (21.0 + 2.2 * amplitude) / 1e3
        duration = float(row["end"] - row["start"])
        self._fixation = (t, t + saccade, t + saccade + duration, kind, distance)
        self._saccade_from = self._last
