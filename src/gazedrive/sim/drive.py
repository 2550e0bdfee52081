"""One drive: a Gymnasium camera env, a policy's actions (or DAgger's oracle mixture), the
bookkeeping CarRacing is scored by, and the episode recorded on request.

:class:`Drive` is what :mod:`gazedrive.sim.lockstep` steps in groups; :class:`DriveSpec`
says which track and how, :class:`DriveResult` what came of it, and :class:`Score` — the one
definition of how a drive is scored, for these drives and the one-track loop of
:func:`gazedrive.eval.closed_loop.drive` alike — counts it. The off-road measure is the car
centre's distance to the track's centre line (:class:`CentreLine`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from gazedrive.data.frames import FrameHistory
from gazedrive.data.writer import write_episode
from gazedrive.sim.cameras import make_camera
from gazedrive.sim.env import FPS, ROAD_HALF_WIDTH
from gazedrive.sim.gym_env import CarRacingCameraEnv, camera_env
from gazedrive.sim.oracles import DEFAULT_ORACLE, Oracle, make_oracle, oracle_params
from gazedrive.sim.recorder import EpisodeRecorder
from gazedrive.sim.shifts import shift_names

# (camera=, frame_size=, max_steps=) → a Gymnasium env whose ``unwrapped`` is a
# CarRacingCameraEnv; picklable (it travels to the workers). Default: the bare camera env.
EnvFactory = Callable[..., Any]
ACTION_LOW = np.array([-1.0, 0.0, 0.0], np.float32)
ACTION_HIGH = np.array([1.0, 1.0, 1.0], np.float32)


@dataclass(frozen=True)
class DriveSpec:
    seed: int  # the track
    max_steps: int = 1000
    beta: float = 0.0  # per-step probability that the oracle's action is executed
    mix_seed: int = 0  # seeds the per-step oracle/policy coin flips
    stop_off_road: float | None = None  # end the drive once this far (units) off the centre line
    record_to: str | None = None  # dataset root to write the drive into as an episode
    episode_index: int = -1
    meta: dict[str, Any] = field(default_factory=dict)  # extra episode metadata
    shift: tuple[str, ...] = ()  # visual shifts the frames are drawn under (sim.shifts)

    def __post_init__(self) -> None:
        object.__setattr__(self, "shift", shift_names(self.shift, "DriveSpec.shift"))
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta must be in [0, 1], got {self.beta}")
        if self.max_steps <= 0:
            raise ValueError(f"max_steps must be positive, got {self.max_steps}")
        if self.record_to is not None and self.episode_index < 0:
            raise ValueError("a recorded drive needs its episode_index")


@dataclass(frozen=True)
class DriveResult:
    seed: int
    reward: float
    lap_fraction: float
    off_road_fraction: float
    lap_finished: bool
    steps: int
    oracle_steps: int = 0  # steps whose executed action was the oracle's


class CentreLine:
    """The closed polyline of a track's centre line, its segments precomputed once, so the
    per-step distance costs one pass over the points."""

    def __init__(self, track_xy: np.ndarray) -> None:
        self.a = np.asarray(track_xy, np.float64)
        self.ab = np.roll(self.a, -1, axis=0) - self.a
        self.ab_ab = np.maximum(np.einsum("ij,ij->i", self.ab, self.ab), 1e-12)

    def distance(self, point: np.ndarray) -> float:
        ap = point - self.a
        t = np.clip(np.einsum("ij,ij->i", ap, self.ab) / self.ab_ab, 0.0, 1.0)
        d = ap - t[:, None] * self.ab
        return float(np.sqrt(np.min(np.einsum("ij,ij->i", d, d))))


def distance_to_centre_line(point: np.ndarray, track_xy: np.ndarray) -> float:
    """Shortest distance from a point to the closed polyline of the centre line."""
    return CentreLine(track_xy).distance(np.asarray(point, np.float64))


class Score:
    """How a CarRacing drive is scored: the env reward summed over the steps (within the
    step limit, as CarRacing is usually scored), the fraction of steps that end with the
    car's centre off the road (farther than the road half-width from the centre line), the
    fraction of the lap's tiles visited, and whether the lap was finished."""

    def __init__(self, track_xy: np.ndarray) -> None:
        self.centre = CentreLine(track_xy)
        self.tiles = len(track_xy)
        self.total = 0.0
        self.steps = self.off = 0

    def step(self, reward: float, position: np.ndarray) -> float:
        """Count one step: its reward and where it left the car; returns the car centre's
        distance to the centre line (a drive may end on it)."""
        self.total += reward
        self.steps += 1
        distance = self.centre.distance(position)
        self.off += distance > ROAD_HALF_WIDTH
        return distance

    def result(
        self, seed: int, tiles_visited: int, lap_finished: bool, oracle_steps: int = 0
    ) -> DriveResult:
        return DriveResult(
            seed=int(seed),
            reward=float(self.total),
            lap_fraction=tiles_visited / self.tiles,
            off_road_fraction=self.off / max(self.steps, 1),
            lap_finished=bool(lap_finished),
            steps=self.steps,
            oracle_steps=oracle_steps,
        )


class Drive:
    """One Gymnasium camera env driving one track: observation, step, bookkeeping, recording.

    The env is :class:`gazedrive.sim.gym_env.CarRacingCameraEnv` (what
    ``gymnasium.make("gazedrive/CarRacingHood-v0")`` builds), or what ``make_env`` builds
    around one (e.g. with synthetic gaze in ``info``); the policy is shown its observations
    (the HUD-free frame and the speed) and, where the env gives one, its ``info["gaze"]``.
    """

    def __init__(
        self,
        spec: DriveSpec,
        camera: str,
        frame_size: int,
        oracle: dict,
        history: tuple[int, int] = (1, 1),
        make_env: EnvFactory | None = None,
        oracle_name: str = DEFAULT_ORACLE,
    ) -> None:
        oracle_params(oracle_name, oracle)  # a bad name or parameter fails here, not mid-drive
        self.spec, self.camera, self.frame_size = spec, camera, frame_size
        self.env = (make_env or camera_env)(
            camera=camera, frame_size=frame_size, max_steps=spec.max_steps
        )
        self.base: CarRacingCameraEnv = self.env.unwrapped
        if spec.shift:
            self.base.set_shift(spec.shift)
        self.stack = FrameHistory(*history) if history[0] > 1 else None
        self._see(*self.env.reset(seed=spec.seed))
        self.track = self.base.track
        self.score = Score(self.track[:, 2:4])
        # Built on first use: a policy driving alone never asks it, and the racing oracle's
        # line costs ~0.4 s a track to build (most of a short drive).
        self._oracle_choice: tuple[str, dict] = (oracle_name, oracle)
        self._oracle: Oracle | None = None
        self.rng = np.random.default_rng([spec.mix_seed, spec.seed, 2])
        self.recorder = EpisodeRecorder() if spec.record_to else None
        self.oracle_steps = 0
        self.lap = self.done = False

    @property
    def oracle(self) -> Oracle:
        """The expert for this track (labels, β's executed actions, the oracle's own drive)."""
        if self._oracle is None:
            self._oracle = make_oracle(self.track, *self._oracle_choice)
        return self._oracle

    def _see(self, observation: dict, info: dict) -> None:
        """The env's observation of the current state, and what the policy is shown of it."""
        shown = observation["frame"]
        self.observation = shown if self.stack is None else self.stack.push(shown)
        self.speed = float(observation["speed"][0])
        self.gaze = np.asarray(info.get("gaze", (np.nan, np.nan)), np.float32)

    def step(self, action: np.ndarray | None) -> None:
        """Execute the policy's ``action`` (or, with probability beta, the oracle's)."""
        car = self.base.car_state()
        # A policy driving alone and unrecorded never reads the oracle: skip it (a tenth of
        # a step once the frame is cheap; the oracle's state only serves its own answers).
        asks_oracle = action is None or self.spec.beta > 0 or self.recorder is not None
        decision = self.oracle.act(car) if asks_oracle else None  # None: never read below
        use_oracle = action is None or (self.spec.beta > 0 and self.rng.random() < self.spec.beta)
        chosen = decision.action if use_oracle else np.asarray(action, np.float32)
        executed = np.clip(chosen, ACTION_LOW, ACTION_HIGH).astype(np.float32)
        self.oracle_steps += int(use_oracle)
        if self.recorder is not None:
            # The label is the oracle's clean action for this true state (DAgger's expert).
            self.recorder.record(
                self.base.frame,
                self.base.sim_time,
                decision.action,
                executed,
                car,
                decision.target,
                self.base.zoom,
            )
        observation, reward, terminated, truncated, info = self.env.step(executed)
        if self.recorder is not None:
            self.recorder.reward(reward)
        self._see(observation, info)
        distance = self.score.step(reward, self.base.car_state().position)
        lost = self.spec.stop_off_road is not None and distance > self.spec.stop_off_road
        if terminated or truncated or lost:
            self.lap, self.done = bool(info["lap_finished"]), True

    def finish(self) -> dict:
        """The drive's result; writes its episode first when recording."""
        tiles = self.base.tiles_visited()
        if self.recorder is not None and self.recorder.rows:
            episode = self.recorder.episode(
                self.track,
                self.spec.seed,
                self.lap,
                tiles,
                self.camera,
                FPS,
                hud_rows=make_camera(self.camera, self.frame_size).hud_rows,
                **self.spec.meta,
            )
            write_episode(self.spec.record_to, self.spec.episode_index, episode)
        self.env.close()
        return asdict(self.score.result(self.spec.seed, tiles, self.lap, self.oracle_steps))
