"""Closed-loop evaluation: a driver drives CarRacing on held-out tracks.

Offline MSE says how close a driver's actions are to the oracle's on the oracle's own
states; closed loop says whether it can drive, including recovering from its own mistakes.
Each drive reports the env reward within the step limit (1000 steps, as CarRacing is
usually scored), the fraction of the lap's tiles visited, the fraction of steps with the
car's centre off the road (farther than the road half-width from the centre line), and
whether the lap was finished: :class:`gazedrive.sim.drive.Score`, for both loops below.

:func:`evaluate_closed_loop` drives all tracks of one driver in lockstep
(:mod:`gazedrive.sim.lockstep`): each worker process drives groups of tracks, its driver
once per step on the batch of the group's frames. :func:`drive` is the one-track loop (for
videos, and the reference the lockstep results are tested against).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from gazedrive.policy_factory import PolicyFactory
from gazedrive.sim.cameras import CameraView
from gazedrive.sim.drive import DriveResult, DriveSpec, Score, distance_to_centre_line
from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.lockstep import run_groups, summarise
from gazedrive.sim.oracles import DEFAULT_ORACLE, make_oracle

HELD_OUT_SEED_BASE = 900_000  # far from any collect seed (seed·10000 + i for seed < 90)

__all__ = [
    "HELD_OUT_SEED_BASE",
    "DriveResult",
    "OraclePolicy",
    "distance_to_centre_line",
    "drive",
    "drive_specs",
    "evaluate_closed_loop",
    "held_out_seeds",
    "summarise",
]


class Policy(Protocol):
    def reset(self, sim: CarRacingSimulator) -> None: ...

    def act(self, frame: np.ndarray, speed: float) -> np.ndarray: ...


class OraclePolicy:
    """The reference row: the oracle path follower, which reads the car state, not pixels."""

    def __init__(self, name: str = DEFAULT_ORACLE, params: dict | None = None) -> None:
        self.name, self.params = name, params

    def reset(self, sim: CarRacingSimulator) -> None:
        self.sim = sim
        self.oracle = make_oracle(sim.track(), self.name, self.params)

    def act(self, frame: np.ndarray, speed: float) -> np.ndarray:
        return self.oracle.act(self.sim.car_state()).action


def drive_specs(
    seeds: Sequence[int], max_steps: int, shift: tuple[str, ...] = ()
) -> list[DriveSpec]:
    """One unrecorded drive per track seed, ≤ ``max_steps``, under the visual ``shift``: the
    drives every closed-loop evaluation (evaluate, the fusion study) queues."""
    return [DriveSpec(seed=int(s), max_steps=max_steps, shift=tuple(shift)) for s in seeds]


def drive(
    policy: Policy,
    seed: int,
    max_steps: int = 1000,
    camera: str = "top",
    frame_size: int = 96,
    top_frames: bool | None = None,
    shift: tuple[str, ...] = (),
) -> DriveResult:
    """Drive track ``seed`` alone; the policy sees the frames of ``camera`` and the speed,
    drawn under the visual ``shift`` (:mod:`gazedrive.sim.shifts`; default none).

    ``top_frames=True`` makes the env draw its top-down frame even for the hood camera, as
    every drive did before 2026-12-16 (``benchmarks/closed_loop.py``'s old-loop baseline)."""
    view = CameraView(camera, frame_size, shift=tuple(shift))
    sim = view.simulator(max_steps, top_frames=True if top_frames else None)
    try:
        frame = view.frame(sim, sim.reset(seed))
        score = Score(sim.track()[:, 2:4])
        policy.reset(sim)
        while True:
            action = np.asarray(policy.act(frame, sim.car_state().speed), dtype=np.float32)
            result = sim.step(np.clip(action, [-1, 0, 0], [1, 1, 1]).astype(np.float32))
            frame = view.frame(sim, result.frame)
            score.step(result.reward, sim.car_state().position)
            if result.terminated or result.truncated:
                return score.result(seed, sim.tiles_visited(), result.lap_finished)
    finally:
        sim.close()


def held_out_seeds(k: int) -> list[int]:
    return [HELD_OUT_SEED_BASE + i for i in range(k)]


def evaluate_closed_loop(
    make_policy: PolicyFactory | None,
    seeds: Sequence[int],
    max_steps: int = 1000,
    workers: int = 1,
    desc: str = "closed loop",
    progress: bool = True,
    camera: str = "top",
    frame_size: int = 96,
    ray: str | None = None,
    oracle_name: str = DEFAULT_ORACLE,
    oracle: dict | None = None,
    shift: tuple[str, ...] = (),
) -> list[dict]:
    """Drive every seed with the policy that ``make_policy()`` builds in each worker (e.g.
    ``RunPolicy(run)``; None: the oracle), batched over groups of tracks, seeing the frames
    of ``camera`` at ``frame_size`` (the dataset's camera) drawn under the visual ``shift``
    (:mod:`gazedrive.sim.shifts`; default none); one dict per seed. ``ray`` (auto, an
    address or local) drives the groups on a Ray cluster instead of ``workers`` processes.
    ``oracle_name``/``oracle`` (params) pick the expert that drives the None row
    (:func:`gazedrive.sim.oracles.make_oracle`; the dataset's: ``dataset_oracle``)."""
    specs = drive_specs(seeds, max_steps, shift)
    return run_groups(
        specs,
        make_policy,
        camera,
        frame_size,
        workers,
        oracle=oracle,
        progress=progress,
        desc=desc,
        ray=ray,
        oracle_name=oracle_name,
    )
