"""Gymnasium CarRacing-v3, headless, behind gazedrive's simulator interface."""

from __future__ import annotations

import os

# Headless by default: CarRacing renders through pygame, which needs no screen with this.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import gymnasium as gym
import numpy as np
from gymnasium.envs.box2d.car_racing import CarRacing
from gymnasium.wrappers import OrderEnforcing, TimeLimit

from gazedrive.sim.base import CarState, StepResult
from gazedrive.sim.shifts import Shift
from gazedrive.sim.top_camera import TopDownCamera, zoom_at

ENV_ID = "CarRacing-v3"
FPS = 50.0
DEFAULT_MAX_STEPS = 1000
ROAD_HALF_WIDTH = 40 / 6  # CarRacing's TRACK_WIDTH, world units from the centre line


def make_env(max_steps: int = DEFAULT_MAX_STEPS, render_mode: str | None = None) -> gym.Env:
    """A CarRacing-v3 environment with the standard 96×96 observations and a step limit."""
    if max_steps <= 0:
        raise ValueError(f"max_steps must be a positive number of steps, got {max_steps}")
    return gym.make(ENV_ID, max_episode_steps=max_steps, render_mode=render_mode)


class WorldOnlyCarRacing(CarRacing):
    """CarRacing that does not draw its own 96×96 top-down frame: the observation is None.

    The env draws that frame on every step (every road tile through pygame, ~8 ms of a
    ~10 ms step on a 2-core EPYC), also when nobody looks at it: the hood camera draws its
    own view from the Box2D world. The physics, rewards and termination are CarRacing's
    own and unchanged (tested: a hood drive gives the same frames and rewards either way).
    """

    def _render(self, mode: str):
        if mode == "state_pixels":
            return None
        return super()._render(mode)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        result = super().reset(seed=seed, options=options)
        self._share_tile_colours()
        return result

    def _share_tile_colours(self) -> None:
        """Make every road tile's colour a row of one (tiles, 3) array, in ``self.road`` and
        ``self.road_poly`` alike: the contact listener still repaints a tile in place
        (``tile.color[:] = road_color``), and the hood renderer then sees every repaint by
        comparing one array instead of re-reading ~600 colours a frame. The values are
        CarRacing's own, copied exactly (float64)."""
        table = np.array([tile.color for tile in self.road], dtype=np.float64).reshape(-1, 3)
        row_of = {id(tile.color): i for i, tile in enumerate(self.road)}
        self.road_poly = [
            (vertices, table[row_of[id(colour)]]) if id(colour) in row_of else (vertices, colour)
            for vertices, colour in self.road_poly
        ]
        for i, tile in enumerate(self.road):
            tile.color = table[i]


def make_world_only_env(max_steps: int = DEFAULT_MAX_STEPS) -> gym.Env:
    """CarRacing-v3's wrappers (step limit, order enforcing) around :class:`WorldOnlyCarRacing`
    (no env checker: its observation is None by design)."""
    if max_steps <= 0:
        raise ValueError(f"max_steps must be a positive number of steps, got {max_steps}")
    return TimeLimit(OrderEnforcing(WorldOnlyCarRacing()), max_episode_steps=max_steps)


class CarRacingSimulator:
    """CarRacing-v3 with the opening zoom skipped and car state exposed.

    The opening animation zooms in over the first simulated second; frames from it show the
    world at another scale. Setting the env clock to one second before the first render
    skips it, so every recorded frame uses the same camera.

    ``top_frames=False`` skips drawing the env's own top-down frame (``reset`` and ``step``
    give None for it): for cameras that draw their own view, such as the hood camera.
    ``shift``'s world shifts (:mod:`gazedrive.sim.shifts`) redraw the world from each reset
    on; the physics is untouched.
    """

    fps = FPS

    def __init__(
        self,
        max_steps: int = DEFAULT_MAX_STEPS,
        skip_zoom: bool = True,
        top_frames: bool = True,
        shift: Shift | None = None,
    ) -> None:
        self.env = make_env(max_steps) if top_frames else make_world_only_env(max_steps)
        self.top_frames = top_frames
        self.skip_zoom = skip_zoom
        self.camera = TopDownCamera(96, 96)
        self.shift = shift
        self.seed = 0
        self._steps = 0

    @property
    def _u(self):  # the unwrapped CarRacing instance
        return self.env.unwrapped

    def reset(self, seed: int) -> np.ndarray:
        frame, _ = self.env.reset(seed=int(seed))
        self._steps, self.seed = 0, int(seed)
        shifted = bool(self.shift and self.shift.world)
        if shifted:  # after the track is built, before the first frame is drawn
            self.shift.prepare(self._u, self.seed)
        if self.skip_zoom:
            self._u.t = 1.0
        if self.skip_zoom or shifted:
            frame = self._u._render("state_pixels")
        return frame

    def step(self, action: np.ndarray) -> StepResult:
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (3,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 3 finite numbers (steer, gas, brake), got {action}")
        if self.shift:
            self.shift.before_step(self._u, self._steps + 1)  # the world this step is drawn in
        frame, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        return StepResult(
            frame, float(reward), bool(terminated), bool(truncated), bool(info.get("lap_finished"))
        )

    def car_state(self) -> CarState:
        hull = self._u.car.hull
        vx, vy = hull.linearVelocity
        return CarState(
            float(hull.position[0]),
            float(hull.position[1]),
            float(hull.angle),
            float(np.hypot(vx, vy)),
        )

    def track(self) -> np.ndarray:
        return np.asarray(self._u.track, dtype=np.float64)

    @property
    def steps(self) -> int:
        """Steps since the last reset."""
        return self._steps

    @property
    def sim_time(self) -> float:
        return self._steps / self.fps

    @property
    def zoom(self) -> float:
        return zoom_at(self._u.t)

    def tiles_visited(self) -> int:
        return int(self._u.tile_visited_count)

    def close(self) -> None:
        self.env.close()
