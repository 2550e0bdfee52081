"""Closed-loop evaluation: a driver drives CarRacing on held-out tracks.

Offline MSE says how close a driver's actions are to the oracle's on the oracle's own
states; closed loop says whether it can drive, including recovering from its own mistakes.
Each drive reports the env reward, the fraction of the lap's tiles visited, the fraction of
steps with the car's centre off the road (farther than the road half-width from the centre
line), and whether the lap was finished.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np
from tqdm import tqdm

from gazedrive.sim.env import ROAD_HALF_WIDTH, CarRacingSimulator
from gazedrive.sim.oracle import PurePursuitOracle
from gazedrive.sim.view import CameraView

HELD_OUT_SEED_BASE = 900_000  # far from any collect seed (seed·10000 + i for seed < 90)


class Policy(Protocol):
    def reset(self, sim: CarRacingSimulator) -> None: ...

    def act(self, frame: np.ndarray) -> np.ndarray: ...


class OraclePolicy:
    """The reference row: the oracle path follower, which reads the car state, not pixels."""

    def reset(self, sim: CarRacingSimulator) -> None:
        self.sim = sim
        self.oracle = PurePursuitOracle(sim.track())

    def act(self, frame: np.ndarray) -> np.ndarray:
        return self.oracle.act(self.sim.car_state()).action


@dataclass(frozen=True)
class DriveResult:
    seed: int
    reward: float
    lap_fraction: float
    off_road_fraction: float
    lap_finished: bool
    steps: int


def distance_to_centre_line(point: np.ndarray, track_xy: np.ndarray) -> float:
    """Shortest distance from a point to the closed polyline of the centre line."""
    a = track_xy
    b = np.roll(track_xy, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    closest = a + t[:, None] * ab
    return float(np.min(np.linalg.norm(closest - point, axis=1)))


def drive(
    policy: Policy, seed: int, max_steps: int = 1000, camera: str = "top", frame_size: int = 96
) -> DriveResult:
    """Drive track ``seed``; the policy sees the frames of ``camera`` (as it was trained)."""
    sim = CarRacingSimulator(max_steps=max_steps)
    view = CameraView(camera, frame_size)
    try:
        frame = view.frame(sim, sim.reset(seed))
        track_xy = sim.track()[:, 2:4]
        policy.reset(sim)
        total, off, steps, lap = 0.0, 0, 0, False
        while True:
            action = np.asarray(policy.act(frame), dtype=np.float32)
            result = sim.step(np.clip(action, [-1, 0, 0], [1, 1, 1]))
            frame, total, steps = view.frame(sim, result.frame), total + result.reward, steps + 1
            off += distance_to_centre_line(sim.car_state().position, track_xy) > ROAD_HALF_WIDTH
            if result.terminated or result.truncated:
                lap = result.lap_finished
                break
        return DriveResult(
            seed=int(seed),
            reward=float(total),
            lap_fraction=sim.tiles_visited() / len(track_xy),
            off_road_fraction=off / steps,
            lap_finished=bool(lap),
            steps=steps,
        )
    finally:
        sim.close()


def held_out_seeds(k: int) -> list[int]:
    return [HELD_OUT_SEED_BASE + i for i in range(k)]


def _drive_job(args: tuple[Callable[[], Policy], int, int, str, int]) -> dict:
    make_policy, seed, max_steps, camera, frame_size = args
    import torch

    torch.set_num_threads(1)  # one process per core; threads would fight over them
    return asdict(drive(make_policy(), seed, max_steps, camera, frame_size))


def evaluate_closed_loop(
    make_policy: Callable[[], Policy],
    seeds: Sequence[int],
    max_steps: int = 1000,
    workers: int = 1,
    desc: str = "closed loop",
    progress: bool = True,
    camera: str = "top",
    frame_size: int = 96,
) -> list[dict]:
    """Drive every seed with a fresh policy from ``make_policy`` (picklable for workers),
    seeing the frames of ``camera`` at ``frame_size`` (the dataset's camera)."""
    jobs = [(make_policy, int(s), max_steps, camera, frame_size) for s in seeds]
    results: list[dict] = []
    with tqdm(total=len(jobs), desc=desc, unit="track", disable=not progress) as bar:
        if workers <= 1 or len(jobs) <= 1:
            for job in jobs:
                results.append(_drive_job(job))
                bar.update(1)
        else:
            with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
                for r in pool.imap(_drive_job, jobs):
                    results.append(r)
                    bar.update(1)
    return results


def summarise(results: list[dict]) -> dict:
    keys = ("reward", "lap_fraction", "off_road_fraction")
    summary = {k: float(np.mean([r[k] for r in results])) for k in keys}
    summary["laps_finished"] = int(sum(r["lap_finished"] for r in results))
    summary["tracks"] = len(results)
    return summary
