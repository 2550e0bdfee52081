"""Tune the racing oracle's parameters on training tracks: a coordinate search on mean reward.

python benchmarks/tune_oracle.py [--seeds 30] [--rounds 1] [--workers 2] [--start JSON]

Training tracks only: track seeds 0..N−1, the ones ``gazedrive collect`` drives with its
default ``--seed 0`` (episode i drives track seed seed·10000 + i); the held-out tracks
(900000+, :func:`gazedrive.eval.closed_loop.held_out_seeds`) are never driven here. From the
start point (RacingParams' defaults, or ``--start``) each parameter in turn is moved one
step down and one step up; a move is kept where it raises the mean reward over the tracks
(which counts an unfinished lap heavily: its tiles are missing and it runs to the step
limit). Every trial is printed; the last line is the best parameter set as JSON.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
from dataclasses import asdict, replace

import numpy as np

from gazedrive.eval.closed_loop import HELD_OUT_SEED_BASE
from gazedrive.machine import cpu_name
from gazedrive.sim.drive import Score
from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.racing_oracle import RacingOracle, RacingParams

# Each parameter's two moves from its current value, and its allowed range.
MOVES: dict[str, tuple[str, float, float, float]] = {
    # name: (kind, step, low, high); kind "×" multiplies by step and 1/step, "+" adds ±step
    "lateral_accel": ("×", 1.1, 60.0, 300.0),
    "brake_decel": ("×", 1.3, 20.0, 250.0),
    "steer_gain": ("×", 1.2, 0.5, 5.0),
    "lookahead": ("+", 1.0, 1.0, 15.0),
    "lookahead_per_speed": ("×", 1.25, 0.02, 0.3),
    "gas_steer_cut": ("+", 0.15, 0.0, 0.9),  # 1 would give no gas at full lock, at rest too
    "margin": ("+", 0.5, 1.0, 5.0),
    "preview": ("+", 0.05, 0.0, 0.4),
    "brake_gain": ("×", 2.0, 0.01, 0.5),
}


def drive(args: tuple[int, dict]) -> tuple[float, bool, int, float]:
    seed, params = args
    sim = CarRacingSimulator(top_frames=False)  # the oracle reads the state, not frames
    try:
        sim.reset(seed)
        track = sim.track()
        oracle, score = RacingOracle(track, RacingParams(**params)), Score(track[:, 2:4])
        while True:
            result = sim.step(oracle.act(sim.car_state()).action)
            score.step(result.reward, sim.car_state().position)
            if result.terminated or result.truncated:
                r = score.result(seed, sim.tiles_visited(), result.lap_finished)
                return r.reward, r.lap_finished, r.steps, r.off_road_fraction
    finally:
        sim.close()


def evaluate(pool, seeds: list[int], params: dict) -> dict:
    # chunksize: each worker keeps the same tracks, so its racing-line cache stays warm.
    chunk = -(-len(seeds) // 2)
    results = pool.map(drive, [(s, params) for s in seeds], chunksize=chunk)
    rewards = np.array([r[0] for r in results])
    laps = [r for r in results if r[1]]
    return {
        "reward": float(rewards.mean()),
        "laps": len(laps),
        "steps_per_lap": float(np.mean([r[2] for r in laps])) if laps else float("nan"),
        "off_road": float(np.mean([r[3] for r in results])),
    }


def candidates(name: str, value: float) -> list[float]:
    kind, step, low, high = MOVES[name]
    moved = [value / step, value * step] if kind == "×" else [value - step, value + step]
    return [round(float(np.clip(v, low, high)), 4) for v in moved if low <= v <= high]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=30, help="training track seeds 0..N−1")
    parser.add_argument("--rounds", type=int, default=1, help="passes over the parameters")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--start", default="{}", help="JSON: RacingParams fields to start from")
    args = parser.parse_args()
    seeds = list(range(args.seeds))
    if max(seeds) >= HELD_OUT_SEED_BASE:
        raise SystemExit("tune on training seeds only (below the held-out 900000)")
    best = asdict(replace(RacingParams(), **json.loads(args.start)))
    print(f"CPU: {cpu_name()}; training track seeds 0..{args.seeds - 1}, {args.workers} workers")
    with mp.get_context("spawn").Pool(args.workers) as pool:
        score = evaluate(pool, seeds, best)
        print(f"start {json.dumps(best)}\n  -> {score}", flush=True)
        for round_ in range(args.rounds):
            for name in MOVES:
                for value in candidates(name, best[name]):
                    trial = {**best, name: value}
                    RacingParams(**trial)  # a move outside the valid set fails here, loudly
                    result = evaluate(pool, seeds, trial)
                    kept = result["reward"] > score["reward"]
                    print(
                        f"round {round_} {name}={value}: reward {result['reward']:.1f} "
                        f"laps {result['laps']}/{len(seeds)} steps/lap "
                        f"{result['steps_per_lap']:.0f} off-road {result['off_road']:.4f}"
                        f"{'  kept' if kept else ''}",
                        flush=True,
                    )
                    if kept:
                        best, score = trial, result
    print(f"best {score}")
    print(json.dumps(best))


if __name__ == "__main__":
    main()
