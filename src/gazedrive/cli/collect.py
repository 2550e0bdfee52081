"""``gazedrive collect``: record oracle driving."""

from __future__ import annotations

import argparse

from gazedrive.cli.common import positive_int
from gazedrive.sim.collect import CollectConfig, collect

EPILOG = """\
examples:
  gazedrive collect --episodes 4 --workers 2 --out runs/demo
  gazedrive collect --episodes 40 --noise 0.3 --out runs/noisy   # includes recoveries
  gazedrive collect --episodes 80 --out runs/demo --resume        # add episodes 4..79

Episode i drives the track of seed `seed*10000 + i`; every fifth episode (i % 5 == 4) is
held out as the test split. Each episode is written whole (temp file, then rename), so
Ctrl-C keeps finished episodes and --resume records the rest.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "collect",
        help="record the oracle path follower driving CarRacing (frames, actions, poses)",
        description="Record frames, the oracle's actions, sim timestamps, car pose, the "
        "look-ahead target and the track centre line, one file set per episode.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="output dataset folder")
    p.add_argument(
        "--episodes", type=positive_int, default=10, help="episodes to record (default 10)"
    )
    p.add_argument("--workers", type=positive_int, default=1, help="parallel processes (default 1)")
    p.add_argument("--seed", type=int, default=0, help="base seed of the tracks (default 0)")
    p.add_argument("--max-steps", type=positive_int, default=1000, help="step limit per episode")
    p.add_argument(
        "--noise",
        type=float,
        default=0.0,
        help="std of a correlated steering perturbation the car executes; labels stay the "
        "oracle's clean action, so the data shows recoveries (default 0)",
    )
    p.add_argument(
        "--camera",
        choices=("top", "hood"),
        default="top",
        help="top: CarRacing's top-down chase view (default); hood: a first-person road view "
        "drawn from the same world (no HUD)",
    )
    p.add_argument(
        "--frame-size",
        type=positive_int,
        default=96,
        help="frame width and height in pixels, hood camera only (default 96)",
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="continue an interrupted collection")
    mode.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gazedrive.errors import GazedriveError

    try:
        config = CollectConfig(
            episodes=args.episodes,
            seed=args.seed,
            max_steps=args.max_steps,
            noise=args.noise,
            camera=args.camera,
            frame_size=args.frame_size,
        )
    except ValueError as exc:
        raise GazedriveError(str(exc)) from exc
    index = collect(
        config, args.out, args.workers, args.resume, args.overwrite, not args.no_progress
    )
    laps = int(index["lap_finished"].sum()) if len(index) else 0
    print(
        f"{args.out}: {len(index)} episodes, {int(index['length'].sum())} frames, {laps} laps finished"
    )
    return 0
