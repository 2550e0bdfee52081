"""The oracle path follower: pure pursuit on the centre line with a curvature speed profile.

This stands in for the "oracle path follower of the simulator" that recorded the paper's
driving data (section 4). Steering aims at a look-ahead point on the centre line whose
distance grows with speed (pure pursuit). The target speed at each centre-line point is the
speed at which lateral acceleration stays under ``lateral_accel`` given the local curvature;
looking ``horizon`` units ahead, the car must be able to brake down to every upcoming limit
at ``brake_decel``. Gas is eased off while steering hard because CarRacing's rear-wheel drive
spins the car out under full throttle in a bend.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from gazedrive.sim.base import CarState


@dataclass(frozen=True)
class OracleParams:
    lookahead: float = 10.0  # world units at standstill
    lookahead_per_speed: float = 0.15  # extra look-ahead units per unit/s of speed
    steer_gain: float = 2.0  # steering command per radian of heading error
    lateral_accel: float = 160.0  # units/s² allowed in bends
    brake_decel: float = 25.0  # units/s² assumed when planning to slow down
    max_speed: float = 100.0
    min_speed: float = 20.0
    horizon: float = 80.0  # units of road ahead checked for speed limits
    gas_gain: float = 0.2
    brake_gain: float = 0.1
    max_gas: float = 1.0
    max_brake: float = 0.5
    gas_steer_cut: float = 0.8  # gas is scaled by (1 - cut·|steer|)

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"OracleParams.{name} must be a finite number ≥ 0, got {value}")
        if self.min_speed > self.max_speed:
            raise ValueError("OracleParams.min_speed must not exceed max_speed")


def nearest_point(points: np.ndarray, last: int, position: np.ndarray) -> int:
    """The centre-line point nearest ``position``, searched in a window around the ``last``
    one, so a track that loops close to itself cannot make a follower jump ahead to another
    part of the lap (both oracles follow a line this way)."""
    window = (last + np.arange(-5, 30)) % len(points)
    dist = np.linalg.norm(points[window] - position, axis=1)
    return int(window[np.argmin(dist)])


def walk_along(segment: np.ndarray, start: int, distance: float) -> int:
    """The index ``distance`` along a closed line from ``start`` (``segment[j]``: the length
    from point j to the next)."""
    n, j, travelled = len(segment), start, 0.0
    while travelled < distance:
        travelled += segment[j]
        j = (j + 1) % n
    return j


@dataclass(frozen=True)
class OracleDecision:
    action: np.ndarray  # steer, gas, brake
    target: np.ndarray  # the look-ahead point (x, y) steered at
    nearest_index: int  # centre-line point nearest the car
    target_speed: float


class PurePursuitOracle:
    """Drives one track; call :meth:`act` once per step with the car's state."""

    def __init__(self, track: np.ndarray, params: OracleParams | None = None) -> None:
        track = np.asarray(track, dtype=np.float64)
        if track.ndim != 2 or track.shape[1] < 2 or len(track) < 3:
            raise ValueError(f"track must be (N ≥ 3, ≥ 2) centre-line points, got {track.shape}")
        self.params = params or OracleParams()
        self.points = track[:, -2:]  # (x, y): CarRacing rows are (alpha, beta, x, y)
        step = np.roll(self.points, -1, axis=0) - self.points
        self.segment = np.linalg.norm(step, axis=1)
        self.speed_limit = self._speed_limits(step)
        self._index = 0

    def _speed_limits(self, step: np.ndarray) -> np.ndarray:
        p = self.params
        heading = np.arctan2(step[:, 1], step[:, 0])
        turn = np.angle(np.exp(1j * (np.roll(heading, -1) - heading)))
        curvature = np.abs(turn) / np.maximum(self.segment, 1e-9)
        # A 5-point circular moving average: single-point kinks are polygon noise, not bends.
        padded = np.concatenate([curvature[-2:], curvature, curvature[:2]])
        curvature = np.convolve(padded, np.ones(5) / 5, mode="valid")
        return np.clip(
            np.sqrt(p.lateral_accel / np.maximum(curvature, 1e-9)), p.min_speed, p.max_speed
        )

    def _nearest(self, position: np.ndarray) -> int:
        self._index = nearest_point(self.points, self._index, position)
        return self._index

    def _walk(self, start: int, distance: float) -> int:
        return walk_along(self.segment, start, distance)

    def target_speed(self, start: int) -> float:
        p, n = self.params, len(self.points)
        limit, travelled, k = p.max_speed, 0.0, start
        while travelled < p.horizon:
            limit = min(limit, math.sqrt(self.speed_limit[k] ** 2 + 2 * p.brake_decel * travelled))
            travelled += self.segment[k]
            k = (k + 1) % n
        return limit

    def act(self, car: CarState) -> OracleDecision:
        p = self.params
        pos, fwd = car.position, car.forward
        nearest = self._nearest(pos)
        target = self.points[self._walk(nearest, p.lookahead + p.lookahead_per_speed * car.speed)]
        rel = target - pos
        # Signed angle from the heading to the target; positive means the target is to the left.
        error = math.atan2(fwd[0] * rel[1] - fwd[1] * rel[0], float(fwd @ rel))
        steer = float(np.clip(-p.steer_gain * error, -1.0, 1.0))  # CarRacing: negative = left
        v_target = self.target_speed(nearest)
        if car.speed < v_target:
            gas_cap = p.max_gas * (1.0 - p.gas_steer_cut * abs(steer))
            gas, brake = float(np.clip(p.gas_gain * (v_target - car.speed), 0.0, gas_cap)), 0.0
        else:
            gas, brake = (
                0.0,
                float(np.clip(p.brake_gain * (car.speed - v_target), 0.0, p.max_brake)),
            )
        action = np.array([steer, gas, brake], dtype=np.float32)
        return OracleDecision(action, target.copy(), nearest, v_target)
