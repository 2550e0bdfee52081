"""``gazedrive dagger RUN --out OUT``: DAgger with the oracle as expert, from a trained driver."""

from __future__ import annotations

import argparse

from gazedrive.cli.common import positive_int

EPILOG = """\
examples:
  gazedrive train driver --data DS --speed-input --out runs/m1s        # round 0: plain cloning
  gazedrive dagger runs/m1s --out runs/m1s_dagger                       # 3 rounds of DAgger
  gazedrive dagger runs/m1s --out runs/m1s_dagger                       # after a kill: resumes
  gazedrive evaluate ...  /  gazedrive drive --model runs/m1s_dagger --video lap.gif

Each round drives the current driver on fresh training tracks (seeds 500000+, never the
held-out 900000+), the oracle's action executed with probability β_i = β0^i per step, labels
every visited frame with the oracle's action for that true state, appends the drives to
OUT/data (hard links to the base dataset's episodes + the new ones) and fine-tunes the driver
on all of it. Works for Model1/2/3: their attention nets are frozen and need no new gaze.
OUT ends as a driver run folder (the last round's); OUT/dagger.json has the per-round curve.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "dagger",
        help="DAgger with the oracle as expert: drive, label, aggregate, retrain",
        description="Improve a trained driver with DAgger rounds (Ross et al. 2011).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", help="a trained driver run folder (gazedrive train driver)")
    p.add_argument("--out", required=True, help="DAgger folder to write (resumed if it exists)")
    p.add_argument("--rounds", type=positive_int, default=3, help="DAgger rounds (3)")
    p.add_argument(
        "--drives-per-round", type=positive_int, default=8, help="tracks driven per round (8)"
    )
    p.add_argument(
        "--epochs-per-round", type=positive_int, default=2, help="fine-tuning epochs (2)"
    )
    p.add_argument("--beta0", type=float, default=0.5, help="β_i = beta0^i (0.5)")
    p.add_argument("--max-steps", type=positive_int, default=1000, help="steps per drive (1000)")
    p.add_argument(
        "--curve-tracks", type=int, default=4, help="validation tracks per round's curve (4)"
    )
    p.add_argument("--workers", type=positive_int, default=2, help="simulator processes (2)")
    p.add_argument("--seed", type=int, default=0, help="which DAgger tracks (0..39)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gazedrive.errors import GazedriveError
    from gazedrive.train.dagger import DaggerConfig, dagger

    try:
        config = DaggerConfig(
            rounds=args.rounds,
            drives_per_round=args.drives_per_round,
            max_steps=args.max_steps,
            beta0=args.beta0,
            epochs_per_round=args.epochs_per_round,
            curve_tracks=args.curve_tracks,
            workers=args.workers,
            seed=args.seed,
        )
    except ValueError as exc:
        raise GazedriveError(f"dagger: {exc}") from exc
    state = dagger(args.run, args.out, config, progress=not args.no_progress)
    for r in state["rounds"]:
        curve = r.get("curve") or {}
        print(
            f"round {r['round']} (β {r['beta']:.3g}): validation reward "
            f"{curve.get('reward', float('nan')):.1f}, laps {curve.get('laps_finished', '-')}"
            f"/{curve.get('tracks', '-')}"
        )
    print(f"{args.out}: the last round's driver (a run folder for evaluate / drive --model)")
    return 0
