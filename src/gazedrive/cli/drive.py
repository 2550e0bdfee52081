"""``gazedrive drive``: drive CarRacing yourself (--human), recording the mouse as gaze."""

from __future__ import annotations

import argparse
from pathlib import Path

from gazedrive.cli.common import positive_int

EPILOG = """\
examples:
  gazedrive drive --human --out runs/me              # track seed 0, new dataset or next episode
  gazedrive drive --human --out runs/me --seed 7 --scale 8

Arrow keys drive (left/right steer, up gas, down brake), Esc ends the drive. Keep the mouse
pointer where you look: it is recorded as the gaze stream (source "mouse"), as SALICON used
mouse tracking in place of an eye tracker. The episode's label columns steer/gas/brake are
YOUR action; the oracle's action for the same state is stored as oracle_steer/gas/brake.
Then: gazedrive sync runs/me && gazedrive salmaps runs/me
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "drive",
        help="drive CarRacing yourself; the mouse pointer is recorded as gaze",
        description="Drive in a window and record a normal episode plus a gaze stream.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument(
        "--human",
        action="store_true",
        help="you drive with the keyboard; the mouse is the gaze proxy",
    )
    p.add_argument("--out", required=True, help="dataset folder (created if missing)")
    p.add_argument("--seed", type=int, default=0, help="track seed (default 0)")
    p.add_argument("--episode", type=int, help="episode index (default: the next free one)")
    p.add_argument("--max-steps", type=positive_int, default=1000, help="step limit (default 1000)")
    p.add_argument("--scale", type=positive_int, default=6, help="window pixels per frame pixel")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.human:
        return run_human(args)
    raise AssertionError("argparse requires one mode")


def run_human(args: argparse.Namespace) -> int:
    from gazedrive.gaze.mouse import open_window, record_human_episode

    screen = open_window((96 * args.scale, 96 * args.scale))
    index = record_human_episode(
        Path(args.out), args.seed, screen, args.scale, args.max_steps, args.episode
    )
    print(f"{args.out}: episode {index} written with its mouse gaze stream")
    return 0
