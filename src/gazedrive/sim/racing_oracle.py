"""A faster oracle: a racing line inside the road and a speed plan that brakes before bends.

:class:`RacingOracle` answers ``act(car) -> OracleDecision`` from the car's true state and the
track only, like :class:`gazedrive.sim.oracle.PurePursuitOracle` (``make_oracle(track,
"racing")`` in :mod:`gazedrive.sim.oracles`); the pursuit oracle follows the centre line at
cautious speeds (planned braking 25 units/s², lateral 160, eased throttle) and needs ~850
steps a lap; this one needs ~650.

Method, built once per track (deterministic, cached per track):

1. **Line.** Offsets n along the tiles' cross direction (cos β, sin β) of CarRacing's track
   rows minimise the bending energy Σ θᵢ²/mᵢ ≈ ∫κ² ds (θᵢ the turn at point i, mᵢ the mean
   length of its segments) with |n| ≤ ROAD_HALF_WIDTH − ``margin``: projected gradient
   descent with Nesterov momentum, ``smoothing`` iterations from the centre line. The car's
   wheels sit 1.4 units either side of its centre, so with a margin ≥ 1.4 they stay on the
   road tiles; a tile counts as visited when a wheel touches it (CarRacing's
   ``FrictionDetector``) and every tile spans the road's full width, so a line inside the
   road crosses every tile and the lap counts (``lap_finished`` needs all of them: tile 0 is
   touched at the start).
2. **Speed plan.** κ of the line (circle through each point and the points 2 before and
   after), v ≤ √(``lateral_accel``/κ) and ≤ ``max_speed``; a forward pass limits speeding up
   to ``accel`` (v[i+1]² ≤ v[i]² + 2·accel·s), a backward pass limits slowing down to
   ``brake_decel`` (v[i]² ≤ v[i+1]² + 2·brake·s); two laps of each settle the wrap-around.
3. **Control, per step.** Pure pursuit on the line: aim at the line point ``lookahead`` +
   ``lookahead_per_speed``·v ahead of the nearest one, steer ``steer_gain`` × the wheel angle
   of the arc through it (atan(2·L·sin α / d), L = 3.24 the wheelbase). Below the planned
   speed (read ``preview`` seconds ahead) gas ``gas_gain``·(v_plan − v), capped at
   1 − ``gas_steer_cut``·|steer|/0.4 (CarRacing's rear-wheel drive spins the car out under
   full throttle at full lock): full throttle on straights; above it, brake
   ``brake_gain``·(v − v_plan) up to ``max_brake`` (below 0.9, which locks the wheels and
   leaves no grip to steer with).
4. **Recovery.** The plan is the grip limit on the line; off it (on grass, 60 % of the road's
   grip) or sideways the same speed slides the car further off, and a car that spun circled on
   the grass for the rest of the drive (collect's steering noise 0.2 left the unrecovering
   oracle off the road ~80 % of the time). So the planned speed is capped: from the plan at
   ``line_tolerance`` units off the line down to ``recover_speed`` at ``recover_distance``
   units further, and at ``recover_speed`` whenever the heading is more than
   ``heading_tolerance`` off the line's; a target behind the car (after a spin) is turned to
   at full lock. The clean drive almost never meets the cap (the held-out benchmark moved by
   −0.6 reward); it matters for collect's noisy drives and for DAgger's labels, which are the
   oracle's answers in the states a learning driver leaves it in.

Car limits, measured on the real simulator (gymnasium 1.4.0 CarRacing-v3) with road friction
everywhere (FRICTION_LIMIT ÷ 0.6 with every tile's ``road_friction`` 0.6, so grass and tiles
both grip like road) and ``car.step`` + ``world.Step`` at 50 Hz, from rest in open space:

- top speed 100.0 units/s: Box2D moves a body at most 2 units a step (b2_maxTranslation);
- full throttle, straight: 44 units/s² up to 80 units/s, 33 at 80–90, 24 at 90–100
  (``accel`` 40 plans the average below 80; the profile's forward pass only shapes the plan,
  the controller gives full gas whenever below it);
- braking: 200–207 units/s² at brake ≥ 0.9 (wheels locked), 155–207 at 0.7, 126–147 at 0.5,
  78–90 at 0.3 (from 60 and 90 units/s down to 20); coasting loses almost nothing;
- grip: steady circles at a fixed steer, speed ramped 1 unit/s per second, give a lateral
  acceleration v·ω of 200–230 units/s² before the car slides (slip angle past 20°; the
  steering joint stops at 0.4 rad, radius 7.8 units at low speed). The plan uses less
  (``lateral_accel``): the line's κ is noisy and the car follows it with lag.

Parameters (:class:`RacingParams`): the defaults were picked by ``python
benchmarks/tune_oracle.py --seeds 30`` (coordinate search on mean reward over training track
seeds 0–29, the tracks ``gazedrive collect --seed 0`` drives; never the held-out 900000+),
starting from hand-set values; BENCHMARKS.md has its output and the held-out result.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import numpy as np

from gazedrive.sim.base import CarState
from gazedrive.sim.env import ROAD_HALF_WIDTH
from gazedrive.sim.oracle import OracleDecision, nearest_point, walk_along

WHEELBASE = 3.24  # CarRacing: front axle 1.60, rear axle 1.64 units from the hull's centre
# Projected gradient descent on the bending energy: step and momentum (stable for CarRacing's
# ~3.5-unit point spacing; 1000 iterations settle the line to within ~2 % of the planned lap time).
SMOOTH_STEP = 0.5
SMOOTH_MOMENTUM = 0.95
STEER_LIMIT = 0.4  # rad: CarRacing's steering joint stops there; larger commands only turn faster


@dataclass(frozen=True)
class RacingParams:
    margin: float = 2.0  # units the line keeps from the road's edge
    smoothing: int = 1000  # iterations of the curvature-minimising line smoother
    lateral_accel: float = 165.0  # units/s² planned in bends
    brake_decel: float = 156.0  # units/s² planned when slowing down
    accel: float = 40.0  # units/s² planned when speeding up
    max_speed: float = 100.0
    min_speed: float = 15.0
    preview: float = 0.05  # s: the target speed is read this far ahead of the car
    lookahead: float = 6.0  # units at standstill
    lookahead_per_speed: float = 0.1  # extra units per unit/s
    steer_gain: float = 2.0  # × the pure-pursuit steering angle
    gas_gain: float = 0.5
    brake_gain: float = 0.025
    max_brake: float = 0.8
    gas_steer_cut: float = 0.65  # gas × (1 − cut·|steer| / STEER_LIMIT)
    # Recovery, for the states a perturbed or learned driver leaves the oracle in (collect's
    # steering noise, DAgger's labels): off the line or sliding, the plan's speed is capped.
    line_tolerance: float = 2.0  # units off the line before the cap starts
    recover_distance: float = (
        5.0  # units beyond the tolerance at which the cap reaches recover_speed
    )
    recover_speed: float = 40.0  # units/s: the cap's floor
    heading_tolerance: float = 0.25  # rad between the car's heading and the line's before the cap

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"RacingParams.{name} must be a finite number ≥ 0, got {value}")
        if self.margin >= ROAD_HALF_WIDTH:
            raise ValueError(
                f"RacingParams.margin must be below the road half width {ROAD_HALF_WIDTH:.2f}, "
                f"got {self.margin}"
            )
        if self.min_speed > self.max_speed:
            raise ValueError("RacingParams.min_speed must not exceed max_speed")
        if isinstance(self.smoothing, bool) or not isinstance(self.smoothing, int):
            raise ValueError(f"RacingParams.smoothing must be a whole number, got {self.smoothing}")
        for name in ("lateral_accel", "brake_decel", "accel", "max_speed"):
            if getattr(self, name) <= 0:
                raise ValueError(f"RacingParams.{name} must be > 0, got {getattr(self, name)}")


def _bending_gradient(centre: np.ndarray, normal: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """∂J/∂offset of the bending energy J = Σ θᵢ² / mᵢ of the closed line centre + offset·normal
    (θᵢ the turn at point i, mᵢ the mean length of its two segments: J ≈ ∫κ² ds)."""
    line = centre + offset[:, None] * normal
    a = line - np.roll(line, 1, 0)  # the segment into point i
    b = np.roll(a, -1, 0)  # the segment out of it
    la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    theta = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.einsum("ij,ij->i", a, b))
    m = (la + lb) / 2
    d_theta, d_m = 2 * theta / m, -(theta**2) / m**2
    # ∂(direction angle of v)/∂v = (−v_y, v_x)/|v|²; θᵢ = angle(b) − angle(a).
    ga = np.stack([-a[:, 1], a[:, 0]], axis=1) / la[:, None] ** 2
    gb = np.stack([-b[:, 1], b[:, 0]], axis=1) / lb[:, None] ** 2
    ua, ub = a / la[:, None], b / lb[:, None]
    t, mm = d_theta[:, None], d_m[:, None]
    grad = np.roll(t * ga, 1, 0) - t * (ga + gb) + np.roll(t * gb, -1, 0)
    grad += 0.5 * (np.roll(-mm * ua, 1, 0) + mm * (ua - ub) + np.roll(mm * ub, -1, 0))
    return np.einsum("ij,ij->i", grad, normal)


@functools.lru_cache(maxsize=64)
def _cached_line(points: bytes, rows: int, margin: float, iterations: int) -> np.ndarray:
    track = np.frombuffer(points, dtype=np.float64).reshape(rows, 4)
    return racing_line(track, margin, iterations)


def racing_line(track: np.ndarray, margin: float, iterations: int) -> np.ndarray:
    """Offsets n along the tiles' cross direction (cos β, sin β) of the line that bends least
    (minimum ∫κ² ds) with |n| ≤ ROAD_HALF_WIDTH − margin: projected gradient descent with
    Nesterov momentum from the centre line (n = 0)."""
    centre, beta = track[:, 2:4], track[:, 1]
    normal = np.stack([np.cos(beta), np.sin(beta)], axis=1)
    bound = ROAD_HALF_WIDTH - margin
    offset, velocity = np.zeros(len(track)), np.zeros(len(track))
    for _ in range(iterations):
        velocity = SMOOTH_MOMENTUM * velocity - SMOOTH_STEP * _bending_gradient(
            centre, normal, offset + SMOOTH_MOMENTUM * velocity
        )
        moved = np.clip(offset + velocity, -bound, bound)
        velocity, offset = moved - offset, moved
    return offset


def curvature(points: np.ndarray, stencil: int = 2) -> np.ndarray:
    """Unsigned curvature of a closed polyline at each point: 1 / the radius of the circle
    through the point and the points ``stencil`` before and after it."""
    a, b, c = np.roll(points, stencil, 0), points, np.roll(points, -stencil, 0)
    ab, bc, ca = b - a, c - b, a - c
    cross = ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0]
    sides = np.linalg.norm(ab, axis=1) * np.linalg.norm(bc, axis=1) * np.linalg.norm(ca, axis=1)
    return 2 * np.abs(cross) / np.maximum(sides, 1e-12)


def speed_profile(
    segment: np.ndarray,
    kappa: np.ndarray,
    lateral_accel: float,
    brake_decel: float,
    accel: float,
    max_speed: float,
    min_speed: float = 0.0,
) -> np.ndarray:
    """The fastest speed at each point of a closed path: v ≤ √(lateral_accel / κ) in bends,
    ≤ max_speed, reachable from the previous point at ``accel`` (forward pass) and able to
    slow to the next point's speed at ``brake_decel`` (backward pass); ``segment[i]`` is the
    length from point i to i + 1. Two laps of each pass settle the wrap-around."""
    n = len(segment)
    v = np.minimum(np.sqrt(lateral_accel / np.maximum(kappa, 1e-12)), max_speed)
    v = np.maximum(v, min_speed)
    for _ in range(2):
        for i in range(n):  # forward: v[i+1]² ≤ v[i]² + 2·accel·segment[i]
            j = (i + 1) % n
            v[j] = min(v[j], math.sqrt(v[i] ** 2 + 2 * accel * segment[i]))
    for _ in range(2):
        for i in range(n - 1, -1, -1):  # backward: v[i]² ≤ v[i+1]² + 2·brake·segment[i]
            j = (i + 1) % n
            v[i] = min(v[i], math.sqrt(v[j] ** 2 + 2 * brake_decel * segment[i]))
    return v


class RacingOracle:
    """Drives one track on its racing line; call :meth:`act` once per step with the car's
    state (the same interface as :class:`gazedrive.sim.oracle.PurePursuitOracle`)."""

    def __init__(self, track: np.ndarray, params: RacingParams | None = None) -> None:
        track = np.asarray(track, dtype=np.float64)
        if track.ndim != 2 or track.shape[1] != 4 or len(track) < 3:
            raise ValueError(
                f"track must be (N ≥ 3, 4) rows (alpha, beta, x, y), got {track.shape}"
            )
        self.params = p = params or RacingParams()
        beta = track[:, 1]
        # The line is a pure function of the track: DAgger and evaluation drive a track many times.
        self.offset = _cached_line(track.tobytes(), len(track), p.margin, p.smoothing)
        normal = np.stack([np.cos(beta), np.sin(beta)], axis=1)
        self.points = track[:, 2:4] + self.offset[:, None] * normal
        self.segment = np.linalg.norm(np.roll(self.points, -1, 0) - self.points, axis=1)
        self.kappa = curvature(self.points)
        self.speed = speed_profile(
            self.segment,
            self.kappa,
            p.lateral_accel,
            p.brake_decel,
            p.accel,
            p.max_speed,
            p.min_speed,
        )
        self._index = 0

    def _nearest(self, position: np.ndarray) -> int:
        self._index = nearest_point(self.points, self._index, position)
        return self._index

    def _walk(self, start: int, distance: float) -> int:
        return walk_along(self.segment, start, distance)

    def act(self, car: CarState) -> OracleDecision:
        p = self.params
        pos, fwd = car.position, car.forward
        nearest = self._nearest(pos)
        ahead = p.lookahead + p.lookahead_per_speed * car.speed
        target = self.points[self._walk(nearest, ahead)]
        rel = target - pos
        alpha = math.atan2(fwd[0] * rel[1] - fwd[1] * rel[0], float(fwd @ rel))
        distance = max(float(np.hypot(*rel)), 1e-6)
        # Pure pursuit: the wheel angle of the arc through the target point.
        wheel = math.atan2(2 * WHEELBASE * math.sin(alpha), distance)
        steer = float(np.clip(-p.steer_gain * wheel, -1.0, 1.0))  # CarRacing: negative = left
        v_target = float(self.speed[self._walk(nearest, p.preview * car.speed)])
        v_target = min(v_target, self._recovery_cap(pos, fwd, nearest, v_target))
        if abs(alpha) > math.pi / 2:  # the target is behind (after a spin): turn at full lock
            steer = -1.0 if alpha > 0 else 1.0
        if car.speed < v_target:
            cap = max(0.0, 1.0 - p.gas_steer_cut * min(abs(steer), STEER_LIMIT) / STEER_LIMIT)
            gas, brake = float(np.clip(p.gas_gain * (v_target - car.speed), 0.0, cap)), 0.0
        else:
            gas = 0.0
            brake = float(np.clip(p.brake_gain * (car.speed - v_target), 0.0, p.max_brake))
        action = np.array([steer, gas, brake], dtype=np.float32)
        return OracleDecision(action, target.copy(), nearest, v_target)

    def _recovery_cap(
        self, pos: np.ndarray, fwd: np.ndarray, nearest: int, planned: float
    ) -> float:
        """The speed allowed away from the line: the plan within ``line_tolerance`` of it and
        with the car heading along it; falling linearly to ``recover_speed`` over the next
        ``recover_distance`` units, and at most ``recover_speed`` when the heading is more than
        ``heading_tolerance`` off the line's. The plan is the grip limit on the line: off it,
        on grass (60 % of the road's grip) or sideways, the same speed slides the car off."""
        p = self.params
        off = float(np.hypot(*(pos - self.points[nearest])))
        tangent = self.points[(nearest + 1) % len(self.points)] - self.points[nearest]
        cos = float(fwd @ tangent) / max(float(np.hypot(*tangent)), 1e-9)
        excess = max(0.0, off - p.line_tolerance)
        cap = planned - (planned - p.recover_speed) * min(
            1.0, excess / max(p.recover_distance, 1e-9)
        )
        if math.acos(max(-1.0, min(1.0, cos))) > p.heading_tolerance:
            cap = min(cap, p.recover_speed)
        return max(cap, min(planned, p.recover_speed))
