"""The small simulator interface every adapter implements.

gazedrive's recorder, oracle, gaze model and closed-loop evaluation speak only to this
interface, so an adapter for another simulator (Deepdrive, CARLA, MetaDrive) is one module
that returns frames, the car's pose and the centre line of the road ahead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class CarState:
    x: float
    y: float
    heading: float  # radians; the car faces (-sin heading, cos heading)
    speed: float  # world units per second

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def forward(self) -> np.ndarray:
        return np.array([-np.sin(self.heading), np.cos(self.heading)])


@dataclass(frozen=True)
class StepResult:
    frame: np.ndarray  # (H, W, 3) uint8 as rendered
    reward: float
    terminated: bool
    truncated: bool
    lap_finished: bool


class Camera(Protocol):
    width: int
    height: int

    def project(
        self, points: np.ndarray, car_xy: np.ndarray, heading: float, zoom: float = ...
    ) -> np.ndarray: ...

    def in_view(self, pixels: np.ndarray, exclude_hud: bool = True) -> np.ndarray: ...


class Simulator(Protocol):
    """What gazedrive needs from a driving simulator."""

    fps: float
    camera: Camera

    def reset(self, seed: int) -> np.ndarray: ...

    def step(self, action: np.ndarray) -> StepResult: ...

    def car_state(self) -> CarState: ...

    def track(self) -> np.ndarray: ...  # (N, 4): alpha, beta, x, y in driving order

    @property
    def sim_time(self) -> float: ...  # seconds since the episode's first recorded frame

    @property
    def zoom(self) -> float: ...

    def close(self) -> None: ...
