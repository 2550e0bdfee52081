"""Oracle quality: the racing oracle against the pursuit one on the same held-out tracks.

python benchmarks/oracle.py [--tracks 100] [--workers 2] [--noise 0.2 --training-tracks]

Both oracles drive the held-out tracks 900000.. (:func:`gazedrive.eval.closed_loop.held_out_seeds`,
never used to tune either) for at most 1000 steps, in one run, on ``--workers`` processes,
through the simulator that does not draw frames (the oracles read the car's state; the
reward does not depend on the camera). Per oracle: reward mean ± std over the tracks, laps
finished, steps per finished lap, the off-road fraction (steps whose end leaves the car's
centre farther than ROAD_HALF_WIDTH from the centre line: :class:`gazedrive.sim.drive.Score`,
as closed-loop evaluation counts it) with its worst track, and the wall time; then the
racing oracle against the pursuit one (the baseline), as a difference and a ratio.

``--noise σ`` drives under collect's steering perturbation (AR(1), correlation 0.9, the
same draw as :func:`gazedrive.sim.collect.record_episode` for ``--seed 0``): how each
oracle copes with the states a perturbed car gets into, which its data and DAgger's labels
are made of. ``--training-tracks`` drives collect's track seeds 0.. instead of the held-out
ones (the ones the recovery was set on).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import time

import numpy as np

from gazedrive.eval.closed_loop import held_out_seeds
from gazedrive.machine import cpu_features, cpu_name
from gazedrive.sim.drive import DriveResult, Score
from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.oracles import make_oracle

ORACLES = ("pursuit", "racing")  # the baseline first


NOISE_CORRELATION = 0.9  # collect's default


def drive(args: tuple[str, int, float]) -> DriveResult:
    name, seed, noise = args
    sim = CarRacingSimulator(top_frames=False)
    try:
        sim.reset(seed)
        track = sim.track()
        oracle, score = make_oracle(track, name), Score(track[:, 2:4])
        # collect's rng for episode `seed` of --seed 0 (track seed = episode there)
        rng, perturbation = np.random.default_rng([0, seed, 1]), 0.0
        innovation = noise * math.sqrt(1 - NOISE_CORRELATION**2)
        while True:
            action = oracle.act(sim.car_state()).action.copy()
            if noise > 0:
                perturbation = NOISE_CORRELATION * perturbation + innovation * rng.normal()
                action[0] = np.clip(action[0] + perturbation, -1.0, 1.0)
            result = sim.step(action)
            score.step(result.reward, sim.car_state().position)
            if result.terminated or result.truncated:
                return score.result(seed, sim.tiles_visited(), result.lap_finished)
    finally:
        sim.close()


def summary(results: list[DriveResult]) -> dict:
    rewards = np.array([r.reward for r in results])
    laps = [r for r in results if r.lap_finished]
    off = np.array([r.off_road_fraction for r in results])
    return {
        "reward": float(rewards.mean()),
        "std": float(rewards.std()),
        "min": float(rewards.min()),
        "laps": len(laps),
        "steps_per_lap": float(np.mean([r.steps for r in laps])) if laps else float("nan"),
        "off_road": float(off.mean()),
        "off_road_max": float(off.max()),
        "unfinished": [r.seed for r in results if not r.lap_finished],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--noise", type=float, default=0.0, help="collect's steering noise σ")
    parser.add_argument(
        "--training-tracks", action="store_true", help="collect's track seeds 0.. instead"
    )
    args = parser.parse_args()
    seeds = list(range(args.tracks)) if args.training_tracks else held_out_seeds(args.tracks)
    kind = "training" if args.training_tracks else "held-out"
    flags = ", ".join(k for k, on in cpu_features().items() if on)
    print(f"CPU: {cpu_name()} ({flags}); {args.workers} worker processes")
    print(
        f"{kind} tracks {seeds[0]}–{seeds[-1]} ({len(seeds)}), ≤ 1000 steps each, "
        f"steering noise {args.noise}\n"
    )
    stats, walls = {}, {}
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for name in ORACLES:
            start = time.perf_counter()
            stats[name] = summary(pool.map(drive, [(name, s, args.noise) for s in seeds]))
            walls[name] = time.perf_counter() - start
    for name in ORACLES:
        s = stats[name]
        print(
            f"{name:8s} reward {s['reward']:6.1f} ± {s['std']:5.1f} (min {s['min']:6.1f})  "
            f"laps {s['laps']}/{len(seeds)}  steps/lap {s['steps_per_lap']:5.1f}  "
            f"off-road {s['off_road']:.2%} (worst track {s['off_road_max']:.2%})  "
            f"{walls[name]:.0f} s"
        )
        if s["unfinished"]:
            print(f"         unfinished: {', '.join(map(str, s['unfinished']))}")
    old, new = stats["pursuit"], stats["racing"]
    print(
        f"\nracing vs pursuit: reward {new['reward'] - old['reward']:+.1f} "
        f"(× {new['reward'] / old['reward']:.3f}), laps {new['laps'] - old['laps']:+d}, "
        f"steps/lap {new['steps_per_lap'] - old['steps_per_lap']:+.1f} "
        f"(× {new['steps_per_lap'] / old['steps_per_lap']:.3f}), off-road "
        f"{(new['off_road'] - old['off_road']) * 100:+.2f} points"
    )


if __name__ == "__main__":
    main()
