"""Does a driver trained in bf16 drive like one trained in fp32? Speed, validation loss and
closed loop, paired by seed, in one run.

Per training seed: Model1 given the speed (the driving section's base driver) trained on the
same data, seed and batch order in fp32 (channels_last) and in bf16 (fp32 master weights);
each drives the held-out tracks 900000+ (1000 steps, CarRacing's scoring). Prints per seed
and precision: training images/s, final validation MSE, reward and laps; then the mean
[95 % t interval] per precision, the paired difference bf16 − fp32, and the seed-to-seed
spread of fp32 (its standard deviation over seeds). This decides whether the driver joins
``gazedrive.train.defaults.BF16_AUTO_TASKS``: bf16 is "validated" for a task when its paired
differences lie within that spread.

With ``--dagger`` each base driver is then improved by the scale's DAgger rounds (the
rounds fine-tune in the base run's precision, on the DAgger tracks its seed picks) and the
DAgger'd drivers are compared the same way, with DAgger's wall time: the drivers that finish
laps, and the training the precision speeds up most.

    python benchmarks/precision.py --out runs/precision [--scale default] [--seeds 3] [--dagger]

Needs a CPU with native bf16 (AVX512-BF16 or AMX) to mean anything; elsewhere bf16 is
emulated and slow. Everything is kept under --out (a rerun skips what is done).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from driving import scored  # benchmarks/driving.py: the closed loop, cached beside the run
from gazedrive import machine
from gazedrive.data.info import DatasetInfo
from gazedrive.eval.closed_loop import held_out_seeds
from gazedrive.eval.stats import t_interval
from gazedrive.reproduce.scales import SCALES
from gazedrive.sim.collect import CollectConfig, collect
from gazedrive.sim.oracles import dataset_oracle
from gazedrive.train.config import resolve_config
from gazedrive.train.loop import fit
from gazedrive.train.precision import bf16_supported


def trained(data: Path, run: Path, seed: int, epochs: int, batch: int, precision: str) -> Path:
    if not (run / "weights.safetensors").is_file():
        config = resolve_config(
            "driver",
            str(data),
            epochs=epochs,
            batch_size=batch,
            seed=seed,
            speed_input=True,
            precision=precision,
        )
        fit(config, run, progress=False)
    return run


def metrics(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--scale", choices=("default", "paper"), default="default")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--tracks", type=int, help="held-out tracks (scale: driving_tracks)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--dagger", action="store_true", help="also compare the DAgger'd drivers")
    args = parser.parse_args()
    scale = SCALES[args.scale]
    tracks = held_out_seeds(args.tracks or scale.driving_tracks)
    out = Path(args.out)
    data = out / "data"
    if not (data / "meta" / "episodes.parquet").is_file():
        config = CollectConfig(
            episodes=scale.episodes,
            max_steps=scale.max_steps,
            noise=scale.noise,
            camera=scale.camera,
        )
        collect(config, data, workers=args.workers, resume=data.exists(), progress=False)
    collected = DatasetInfo.read(data).collect
    expert = dataset_oracle(collected)  # the drives score against the data's own oracle
    print(f"CPU: {machine.describe()}; native bf16: {bf16_supported()}")
    print(
        f"scale {args.scale}: {scale.episodes} episodes, Model1 + speed, {scale.driver_epochs} "
        f"epochs (batch {scale.driver_batch}); {len(tracks)} held-out tracks from {tracks[0]}; "
        f"oracle {expert[0]}"
    )
    rows: dict[str, list[dict]] = {"fp32": [], "bf16": []}
    dagger_rows: dict[str, list[dict]] = {"fp32": [], "bf16": []}
    for seed in range(args.seeds):
        for precision in rows:
            run = out / f"seed_{seed}" / precision
            started = time.perf_counter()
            trained(data, run, seed, scale.driver_epochs, scale.driver_batch, precision)
            history = metrics(run)
            if args.dagger:
                dagger_rows[precision].append(
                    daggered(run, seed, scale, tracks, args.workers, collected, expert)
                )
            drive = scored(
                run,
                tracks,
                args.workers,
                run / "closed_loop_eval.json",
                collected["camera"],
                expert,
            )
            row = {
                "images_per_s": statistics.median(
                    r["images_per_s"] for r in history if "images_per_s" in r
                ),
                "val_loss": history[-1]["val_loss"],
                "reward": drive["reward"],
                "laps": drive["laps_finished"] / drive["tracks"],
            }
            rows[precision].append(row)
            took = f"{time.perf_counter() - started:.0f} s"
            print(
                f"seed {seed} {precision}: {row['images_per_s']:.0f} images/s, val MSE "
                f"{row['val_loss']:.5f}, reward {row['reward']:.1f}, laps {row['laps']:.0%} "
                f"({took}{' with its DAgger and drives' if args.dagger else ''})"
            )
    labels = {"images_per_s": "images/s", "val_loss": "val MSE", "reward": "reward", "laps": "laps"}
    compare(rows, labels)
    if args.dagger:
        for precision, per_seed in dagger_rows.items():
            for seed, row in enumerate(per_seed):
                print(
                    f"seed {seed} {precision} + DAgger: reward {row['reward']:.1f}, laps "
                    f"{row['laps']:.0%}, DAgger {row['seconds']:.0f} s (fine-tuning "
                    f"{row['train_seconds']:.0f} s)"
                )
        dagger_labels = {
            "reward": "reward after DAgger",
            "laps": "laps after DAgger",
            "seconds": "DAgger's wall seconds",
            "train_seconds": "DAgger's fine-tuning seconds",
        }
        compare(dagger_rows, dagger_labels)


def daggered(
    base: Path, seed: int, scale, tracks: list[int], workers: int, collected: dict, expert
) -> dict:
    """The scale's DAgger from ``base`` (kept under it), its drive of the held-out tracks
    and its wall time, whole and fine-tuning's (from dagger.json's per-round seconds)."""
    from gazedrive.train.dagger import DaggerConfig, dagger

    run = base.parent / f"{base.name}_dagger"
    config = DaggerConfig(**scale.dagger_settings(), workers=workers, seed=seed)
    timing = run / "dagger_seconds.json"
    if not timing.is_file():  # timed once, when it ran (a rerun reads it back)
        started = time.perf_counter()
        dagger(base, run, config, progress=False)
        timing.write_text(json.dumps({"seconds": time.perf_counter() - started}))
    rounds = json.loads((run / "dagger.json").read_text())["rounds"]
    drive = scored(run, tracks, workers, run / "closed_loop_eval.json", collected["camera"], expert)
    return {
        "reward": drive["reward"],
        "laps": drive["laps_finished"] / drive["tracks"],
        "seconds": json.loads(timing.read_text())["seconds"],
        "train_seconds": sum(r.get("seconds", {}).get("train", 0.0) for r in rounds),
    }


def compare(rows: dict[str, list[dict]], labels: dict[str, str]) -> None:
    """Per metric: the mean [95 % t] of each precision, the paired bf16 − fp32 and fp32's
    seed-to-seed standard deviation."""
    for key, label in labels.items():
        fp32 = [r[key] for r in rows["fp32"]]
        bf16 = [r[key] for r in rows["bf16"]]
        a, b = t_interval(fp32), t_interval(bf16)
        diff = t_interval([y - x for x, y in zip(fp32, bf16, strict=True)])
        spread = statistics.stdev(fp32) if len(fp32) > 1 else float("nan")
        print(
            f"=> {label}: fp32 {a.mean:.4g} [{a.low:.4g}, {a.high:.4g}], bf16 {b.mean:.4g} "
            f"[{b.low:.4g}, {b.high:.4g}]; bf16 − fp32 {diff.mean:+.4g} [{diff.low:+.4g}, "
            f"{diff.high:+.4g}]; fp32 seed-to-seed std {spread:.4g}"
        )


if __name__ == "__main__":
    main()
