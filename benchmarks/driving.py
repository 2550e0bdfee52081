"""Do the drivers drive? Model1 as the paper trains it, given the speed, and after DAgger,
in closed loop on 20 held-out tracks, over several training seeds.

Per seed: train Model1 (one frame) and Model1 with speed input on the same dataset, run
DAgger rounds from the speed driver, and drive each on the held-out tracks 900000+ (1000
steps, CarRacing's scoring); the oracle drives the same tracks once. Prints one line per
driver and seed, then the mean and 95 % t interval over seeds of the reward and the share
of laps finished. Everything is kept under --out (rerunning skips what is done).

    python benchmarks/driving.py --out runs/driving [--scale default|paper] [--seeds 3]
        [--tracks 100] [--camera hood|top] [--oracle racing|pursuit]

``--scale`` takes the sizes of ``gazedrive reproduce --scale …`` (one definition:
``gazedrive.reproduce.scales``): episodes, driver epochs and batch, DAgger rounds, drives per
round, epochs per round, curve tracks and held-out tracks; a flag given explicitly wins.
The README's driving table came from this script at the default scale (dataset: 10 hood
episodes of up to 1000 steps, noise 0.2; 3 epochs; 3 rounds × 6 drives × 1 epoch).
Each line also gives the reward as published CarRacing results do: mean ± standard
deviation over the tracks (pooled over seeds in the summary lines). ``--camera top`` drives
and records through CarRacing's own chase view (the published agents' view); ``--oracle``
picks the expert that drives the data and labels DAgger (racing by default, as
``gazedrive collect``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from gazedrive import machine
from gazedrive.data.info import DatasetInfo
from gazedrive.eval.closed_loop import evaluate_closed_loop, held_out_seeds, summarise
from gazedrive.eval.stats import t_interval
from gazedrive.models.pipeline import RunPolicy
from gazedrive.reproduce.scales import SCALES
from gazedrive.sim.collect import CollectConfig, collect
from gazedrive.sim.oracles import DEFAULT_ORACLE, ORACLES, dataset_oracle
from gazedrive.train.config import resolve_config
from gazedrive.train.dagger import DaggerConfig, dagger
from gazedrive.train.loop import fit


def trained(data: Path, run: Path, seed: int, epochs: int, batch: int, **options) -> Path:
    if not (run / "weights.safetensors").is_file():
        config = resolve_config(
            "driver", str(data), epochs=epochs, batch_size=batch, seed=seed, **options
        )
        fit(config, run, progress=False)
    return run


def scored(
    run: Path | None, seeds: list[int], workers: int, cache: Path, camera: str, oracle: tuple
) -> dict:
    """Closed-loop summary of a run (None: the data's oracle), cached beside the run per
    number of tracks (a rerun with more tracks drives again)."""
    cache = cache.with_name(f"{cache.stem}_{len(seeds)}{cache.suffix}")
    if cache.is_file():
        return json.loads(cache.read_text())
    policy = None if run is None else RunPolicy(run)
    name, params = oracle
    drives = evaluate_closed_loop(
        policy,
        seeds,
        1000,
        workers,
        progress=False,
        camera=camera,
        frame_size=96,
        oracle_name=name,
        oracle=params,
    )
    rewards = [d["reward"] for d in drives]
    summary = {**summarise(drives), "reward_std": float(np.std(rewards)), "drives": drives}
    cache.write_text(json.dumps(summary))
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--scale", choices=("default", "paper"), default="default")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--tracks", type=int, help="held-out tracks (scale: driving_tracks)")
    parser.add_argument("--episodes", type=int, help="episodes collected (scale: episodes)")
    parser.add_argument("--epochs", type=int, help="driver epochs (scale: driver_epochs)")
    parser.add_argument("--rounds", type=int, help="DAgger rounds (scale: dagger_rounds)")
    parser.add_argument("--drives", type=int, help="drives per round (scale: dagger_drives)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--camera", choices=("hood", "top"), default="hood")
    parser.add_argument("--oracle", choices=ORACLES, default=DEFAULT_ORACLE)
    args = parser.parse_args()
    scale = SCALES[args.scale]
    tracks_n = args.tracks or scale.driving_tracks
    episodes = args.episodes or scale.episodes
    epochs = args.epochs or scale.driver_epochs
    rounds = args.rounds or scale.dagger_rounds
    drives = args.drives or scale.dagger_drives
    out, tracks = Path(args.out), held_out_seeds(tracks_n)
    data = out / "data"
    if not (data / "meta" / "episodes.parquet").is_file():
        config = CollectConfig(
            episodes=episodes,
            max_steps=scale.max_steps,
            noise=scale.noise,
            camera=args.camera,
            oracle_name=args.oracle,
        )
        collect(config, data, workers=args.workers, resume=data.exists(), progress=False)
    expert = dataset_oracle(DatasetInfo.read(data).collect)
    print(
        f"scale {args.scale}: {episodes} episodes, {epochs} epochs (batch {scale.driver_batch}), "
        f"DAgger {rounds} rounds × {drives} drives × {scale.dagger_epochs} epoch(s)"
    )
    print(
        f"CPU: {machine.describe()}; {tracks_n} held-out tracks from {tracks[0]}; "
        f"{args.camera} camera; oracle {expert[0]}"
    )
    oracle = scored(None, tracks, args.workers, out / "oracle_eval.json", args.camera, expert)
    print(
        f"oracle: reward {oracle['reward']:.1f} ± {oracle['reward_std']:.1f}, "
        f"laps {oracle['laps_finished']}/{tracks_n}"
    )
    rows: dict[str, list[dict]] = {
        "Model1": [],
        "Model1 + speed": [],
        "Model1 + speed + DAgger": [],
    }
    for seed in range(args.seeds):
        folder = out / f"seed_{seed}"
        started = time.perf_counter()
        batch = scale.driver_batch
        plain = trained(data, folder / "model1", seed, epochs, batch)
        speed = trained(data, folder / "model1_speed", seed, epochs, batch, speed_input=True)
        settings = {**scale.dagger_settings(), "rounds": rounds, "drives_per_round": drives}
        config = DaggerConfig(**settings, workers=args.workers, seed=seed)
        dagger(speed, folder / "model1_dagger", config, progress=False)
        runs = {
            "Model1": plain,
            "Model1 + speed": speed,
            "Model1 + speed + DAgger": folder / "model1_dagger",
        }
        for name, run in runs.items():
            s = scored(
                run, tracks, args.workers, run / "closed_loop_eval.json", args.camera, expert
            )
            rows[name].append(s)
            print(
                f"seed {seed} {name}: reward {s['reward']:.1f} ± {s['reward_std']:.1f}, "
                f"laps {s['laps_finished']}/"
                f"{s['tracks']}, off road {s['off_road_fraction']:.1%}"
            )
        print(f"seed {seed}: {time.perf_counter() - started:.0f} s")
    for name, per_seed in rows.items():
        reward = t_interval([s["reward"] for s in per_seed])
        laps = t_interval([s["laps_finished"] / s["tracks"] for s in per_seed])
        pooled = np.array([d["reward"] for s in per_seed for d in s["drives"]])
        print(
            f"=> {name}: reward {reward.mean:.1f} [{reward.low:.1f}, {reward.high:.1f}] over "
            f"seeds, {pooled.mean():.1f} ± {pooled.std():.1f} over {len(pooled)} drives; laps "
            f"finished {laps.mean:.0%} [{laps.low:.0%}, {laps.high:.0%}] over {reward.n} seed(s)"
        )


if __name__ == "__main__":
    main()
