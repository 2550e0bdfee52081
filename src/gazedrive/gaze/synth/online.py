"""Synthetic gaze in a live episode: where the synthetic driver looks, one frame at a time.

``gymnasium.make("gazedrive/CarRacingHood-v0", synthetic_gaze=True)`` (or ``...Top-v0``)
builds the camera env of :mod:`gazedrive.sim.gym_env` through :func:`make_env`, the
registered entry point, and wraps it in :class:`SyntheticGazeInfo`, which adds to every
``info``: ``gaze`` (float32 pixel (col, row), NaN when there is none), ``gaze_valid`` and
``gaze_kind`` (one of :data:`gazedrive.gaze.synth.road.KINDS`). The point is the eye's own,
from :mod:`gazedrive.gaze.synth.episodes`'s fixation model, without the tracker's noise, blinks or
clock, which belong to a recording, not to the eye. ``gaze_config`` (a ``SynthGazeConfig``
or a dict of its fields) sets the model.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

from gazedrive import constants
from gazedrive.gaze.synth.config import SynthGazeConfig
from gazedrive.gaze.synth.eye import draw_fixations, min_jerk, road_view
from gazedrive.gaze.synth.road import KINDS, RoadView
from gazedrive.sim.base import Camera, CarState
from gazedrive.sim.gym_env import CarRacingCameraEnv

__all__ = ["OnlineSyntheticGaze", "SyntheticGazeInfo", "make_env"]


def make_env(
    camera: str = "hood",
    frame_size: int = 96,
    render_mode: str | None = None,
    synthetic_gaze: bool = False,
    gaze_config: SynthGazeConfig | dict[str, Any] | None = None,
    max_steps: int | None = None,
    shift: tuple[str, ...] = (),
) -> gym.Env:
    """The registered envs' entry point: the camera env, with synthetic gaze if asked
    (``max_steps`` truncates the unwrapped env, for users that drive it without TimeLimit;
    ``shift``: visual shifts of :mod:`gazedrive.sim.shifts` the frames are drawn under)."""
    env = CarRacingCameraEnv(camera, frame_size, render_mode, max_steps, shift=tuple(shift))
    return SyntheticGazeInfo(env, gaze_config) if synthetic_gaze else env


# gymnasium.make reads the entry point's render modes (to offer its rendering wrappers).
make_env.metadata = CarRacingCameraEnv.metadata  # type: ignore[attr-defined]


def as_gaze_config(values: SynthGazeConfig | dict[str, Any] | None) -> SynthGazeConfig:
    """A ``SynthGazeConfig`` as given, or built from a dict of its fields (None: defaults)."""
    if isinstance(values, SynthGazeConfig):
        return values
    return SynthGazeConfig(**(values or {}))


class SyntheticGazeInfo(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds where the synthetic driver looks to each ``info`` of a :class:`CarRacingCameraEnv`.

    The gaze of an episode is drawn from the env's own generator at reset, so a seeded reset
    replays the same gaze.
    """

    def __init__(
        self, env: gym.Env, gaze_config: SynthGazeConfig | dict[str, Any] | None = None
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, gaze_config=gaze_config)
        gym.Wrapper.__init__(self, env)
        if not isinstance(env.unwrapped, CarRacingCameraEnv):
            raise TypeError(
                "SyntheticGazeInfo wraps a gazedrive CarRacingCameraEnv, "
                f"got {type(env.unwrapped).__name__}"
            )
        self.gaze_config = as_gaze_config(gaze_config)
        self._gaze: OnlineSyntheticGaze | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        base = self.env.unwrapped
        rng = np.random.default_rng(base.np_random.integers(2**63))
        self._gaze = OnlineSyntheticGaze(base.track, base.camera, self.gaze_config, rng)
        return obs, self._with_gaze(info)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._with_gaze(info)

    def _with_gaze(self, info: dict[str, Any]) -> dict[str, Any]:
        if self._gaze is None:  # the env below was reset past this wrapper: no gaze yet
            return info
        base = self.env.unwrapped
        point, kind = self._gaze.point(base.car_state(), base.zoom, base.sim_time)
        # Off the road the road ahead can leave the picture; like sync's output, a point
        # outside the frame (or behind the hood camera) is no gaze: NaN, valid False.
        valid = bool(np.all(np.isfinite(point)) and base.camera.in_view(point))
        info["gaze"] = point if valid else np.full(2, np.nan, np.float32)
        info["gaze_valid"], info["gaze_kind"] = valid, kind
        return info


class OnlineSyntheticGaze:
    """The synthetic gaze model of :mod:`gazedrive.gaze.synth.episodes`, one frame at a time.

    The offline model draws fixations over a recorded episode; here each fixation is drawn
    by the same code (:func:`gazedrive.gaze.synth.eye.draw_fixations`) from the road as it
    is when the previous one ends, and the road point it holds is re-projected every frame
    (:meth:`gazedrive.gaze.synth.road.RoadView.target`). Between fixations the eye moves by
    a main-sequence saccade with the model's minimum-jerk profile. One instance per episode.
    """

    def __init__(
        self,
        track: np.ndarray,
        camera: Camera,
        config: SynthGazeConfig,
        rng: np.random.Generator,
    ) -> None:
        self.track, self.camera, self.config, self.rng = track, camera, config, rng
        # saccade start, fixation start, fixation end (sim seconds), kind code, distance
        self._fixation: tuple[float, float, float, int, float] | None = None
        self._saccade_from: np.ndarray | None = None
        self._last: np.ndarray | None = None

    def point(self, car: CarState, zoom: float, t: float) -> tuple[np.ndarray, str]:
        """Pixel (col, row) the eye is on at sim time ``t``, and the fixation kind."""
        pose = {"x": [car.x], "y": [car.y], "heading": [car.heading], "speed": [car.speed]}
        table = pd.DataFrame({**pose, constants.ZOOM: [zoom]})
        view = road_view(table, self.track, self.camera, self.config)
        if self._fixation is None or t >= self._fixation[2]:
            self._draw(view, t)
        began, start, _, kind, distance = self._fixation
        point = view.target(kind, distance, 0)
        if t < start and self._saccade_from is not None:
            tau = np.clip((t - began) / (start - began), 0.0, 1.0)
            point = self._saccade_from + min_jerk(tau) * (point - self._saccade_from)
        self._last = np.asarray(point, np.float64) if np.all(np.isfinite(point)) else None
        return np.asarray(point, np.float32), KINDS[kind]

    def _draw(self, view: RoadView, t: float) -> None:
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
