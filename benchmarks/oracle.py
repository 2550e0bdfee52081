"""Oracle quality: reward and lap completion of the path follower on track seeds 0–7.

python benchmarks/oracle.py [--seeds 8]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp

import numpy as np

from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.oracle import PurePursuitOracle


def drive(seed: int) -> tuple[int, float, bool, int]:
    sim = CarRacingSimulator()
    sim.reset(seed)
    oracle = PurePursuitOracle(sim.track())
    total, steps = 0.0, 0
    while True:
        result = sim.step(oracle.act(sim.car_state()).action)
        total, steps = total + result.reward, steps + 1
        if result.terminated or result.truncated:
            sim.close()
            return seed, total, result.lap_finished, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    args = parser.parse_args()
    with mp.get_context("spawn").Pool(2) as pool:
        results = pool.map(drive, range(args.seeds))
    for seed, total, lap, steps in results:
        print(
            f"seed {seed}: return {total:6.1f}  lap {'finished' if lap else 'NOT finished'}  {steps} steps"
        )
    returns = np.array([r[1] for r in results])
    laps = sum(r[2] for r in results)
    print(f"mean return {returns.mean():.1f} (min {returns.min():.1f}), laps {laps}/{len(results)}")


if __name__ == "__main__":
    main()
