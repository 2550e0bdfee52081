"""Do the drivers drive? Model1 as the paper trains it, given the speed, and after DAgger,
in closed loop on 20 held-out tracks, over several training seeds.

Per seed: train Model1 (one frame) and Model1 with speed input on the same dataset, run
DAgger rounds from the speed driver, and drive each on the held-out tracks 900000+ (1000
steps, CarRacing's scoring); the oracle drives the same tracks once. Prints one line per
driver and seed, then the mean and 95 % t interval over seeds of the reward and the share
of laps finished. Everything is kept under --out (rerunning skips what is done).

    python benchmarks/driving.py --out runs/driving [--seeds 3] [--tracks 20]

The README's driving table came from this script's steps (dataset: 10 hood episodes of up to
1000 steps, noise 0.2 — the default reproduction's; 3 epochs; 3 rounds × 6 drives × 1 epoch).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gazedrive import machine
from gazedrive.eval.closed_loop import evaluate_closed_loop, held_out_seeds, summarise
from gazedrive.eval.stats import t_interval
from gazedrive.models.pipeline import RunPolicy
from gazedrive.sim.collect import CollectConfig, collect
from gazedrive.train.config import resolve_config
from gazedrive.train.dagger import DaggerConfig, dagger
from gazedrive.train.loop import fit


def trained(data: Path, run: Path, seed: int, epochs: int, **options) -> Path:
    if not (run / "weights.safetensors").is_file():
        config = resolve_config("driver", str(data), epochs=epochs, seed=seed, **options)
        fit(config, run, progress=False)
    return run


def scored(run: Path | None, seeds: list[int], workers: int, cache: Path) -> dict:
    """Closed-loop summary of a run (None: the oracle), cached beside the run."""
    if cache.is_file():
        return json.loads(cache.read_text())
    policy = None if run is None else RunPolicy(run)
    drives = evaluate_closed_loop(
        policy, seeds, 1000, workers, progress=False, camera="hood", frame_size=96
    )
    summary = {**summarise(drives), "drives": drives}
    cache.write_text(json.dumps(summary))
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--tracks", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    out, tracks = Path(args.out), held_out_seeds(args.tracks)
    data = out / "data"
    if not (data / "meta" / "episodes.parquet").is_file():
        config = CollectConfig(episodes=args.episodes, noise=0.2, camera="hood")
        collect(config, data, workers=args.workers, resume=data.exists(), progress=False)
    print(f"CPU: {machine.describe()}; {args.tracks} held-out tracks from {tracks[0]}")
    oracle = scored(None, tracks, args.workers, out / "oracle_eval.json")
    print(f"oracle: reward {oracle['reward']:.1f}, laps {oracle['laps_finished']}/{args.tracks}")
    rows: dict[str, list[dict]] = {
        "Model1": [],
        "Model1 + speed": [],
        "Model1 + speed + DAgger": [],
    }
    for seed in range(args.seeds):
        folder = out / f"seed_{seed}"
        started = time.perf_counter()
        plain = trained(data, folder / "model1", seed, args.epochs)
        speed = trained(data, folder / "model1_speed", seed, args.epochs, speed_input=True)
        config = DaggerConfig(rounds=args.rounds, workers=args.workers, seed=seed)
        dagger(speed, folder / "model1_dagger", config, progress=False)
        runs = {
            "Model1": plain,
            "Model1 + speed": speed,
            "Model1 + speed + DAgger": folder / "model1_dagger",
        }
        for name, run in runs.items():
            s = scored(run, tracks, args.workers, run / "closed_loop_eval.json")
            rows[name].append(s)
            print(
                f"seed {seed} {name}: reward {s['reward']:.1f}, laps {s['laps_finished']}/"
                f"{s['tracks']}, off road {s['off_road_fraction']:.1%}"
            )
        print(f"seed {seed}: {time.perf_counter() - started:.0f} s")
    for name, per_seed in rows.items():
        reward = t_interval([s["reward"] for s in per_seed])
        laps = t_interval([s["laps_finished"] / s["tracks"] for s in per_seed])
        print(
            f"=> {name}: reward {reward.mean:.1f} [{reward.low:.1f}, {reward.high:.1f}], laps "
            f"finished {laps.mean:.0%} [{laps.low:.0%}, {laps.high:.0%}] over {reward.n} seed(s)"
        )


if __name__ == "__main__":
    main()
