"""``gazedrive collect``: record oracle driving."""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import (
    add_no_progress,
    add_ray,
    add_resume_overwrite,
    positive_int,
    verb_parser,
)
from gazedrive.cli.config_options import add_config_options, config_from_args
from gazedrive.machine import usable_cores
from gazedrive.sim.collect import CollectConfig, collect

EPILOG = """\
examples:
  gazedrive collect --episodes 4 --workers 2 --out runs/demo
  gazedrive collect --episodes 40 --noise 0.3 --out runs/noisy   # includes recoveries
  gazedrive collect --episodes 80 --out runs/demo --resume        # add episodes 4..79
  gazedrive collect --episodes 400 --ray auto --out /shared/runs/big   # on a Ray cluster

Episode i drives the track of seed `seed*10000 + i`; every fifth episode (i % 5 == 4) is
held out as the test split. Each episode is written whole (temp file, then rename), so
Ctrl-C keeps finished episodes and --resume records the rest.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = verb_parser(
        sub,
        "collect",
        help="record the oracle path follower driving CarRacing (frames, actions, poses)",
        description="Record frames, the oracle's actions, sim timestamps, car pose, the "
        "look-ahead target and the track centre line, one file set per episode.",
        epilog=EPILOG,
    )
    p.add_argument("--out", required=True, help="output dataset folder")
    add_config_options(p, CollectConfig, exclude=("oracle",))
    p.add_argument(
        "--workers",
        type=positive_int,
        metavar="N",
        help="parallel processes; the episodes do not depend on it (default: the cores this "
        "process may use)",
    )
    add_ray(p)
    add_resume_overwrite(
        p, resume="continue an interrupted collection", overwrite="replace an existing dataset"
    )
    add_no_progress(p)
    p.set_defaults(func=run, writes=lambda args: args.out)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(CollectConfig, args)
    index = collect(
        config,
        args.out,
        args.workers or usable_cores(),
        args.resume,
        args.overwrite,
        not args.no_progress,
        ray=args.ray,
    )
    laps = int(index["lap_finished"].sum()) if len(index) else 0
    print(
        f"{args.out}: {len(index)} episodes, {int(index['length'].sum())} frames, {laps} laps finished"
    )
    return 0
