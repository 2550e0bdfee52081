"""``gazedrive dagger RUN --out OUT``: DAgger with the oracle as expert, from a trained driver."""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import add_no_progress, add_ray, verb_parser
from gazedrive.cli.config_options import add_config_options, config_from_args
from gazedrive.train.dagger import DaggerConfig

EPILOG = """\
examples:
  gazedrive train driver --data DS --speed-input --out runs/m1s        # round 0: plain cloning
  gazedrive dagger runs/m1s --out runs/m1s_dagger                       # 3 rounds of DAgger
  gazedrive dagger runs/m1s --out runs/m1s_dagger                       # after a kill: resumes
  gazedrive drive --model runs/m1s_dagger --video lap.gif

Each round drives the current driver on fresh training tracks (seeds 500000+, never the
held-out 900000+), the oracle's action executed with probability β_i = β0^i per step, labels
every visited frame with the oracle's action for that true state, appends the drives to
OUT/data (hard links to the base dataset's episodes + the new ones) and fine-tunes the driver
on all of it. Works for Model1/2/3: their attention nets are frozen and need no new gaze.
Drivers trained on the true gaze maps (--input gaze, any fusion) get the synthetic driver's
gaze of each drive, synced and mapped like the dataset's; a person's gaze (mouse, Tobii,
OGAMA, EyeLink) is refused: nobody watched the drives.
OUT ends as a driver run folder: the round with the best validation reward on the per-round
curve (tracks 800000+, never the held-out ones; --pick last: the last round's), as Ross et
al. return the best policy on validation; OUT/dagger.json has the curve and the round picked.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = verb_parser(
        sub,
        "dagger",
        help="DAgger with the oracle as expert: drive, label, aggregate, retrain",
        description="Improve a trained driver with DAgger rounds (Ross et al. 2011).",
        epilog=EPILOG,
    )
    p.add_argument("run", help="a trained driver run folder (gazedrive train driver)")
    p.add_argument("--out", required=True, help="DAgger folder to write (resumed if it exists)")
    add_config_options(p, DaggerConfig)
    add_ray(p)
    add_no_progress(p)
    p.set_defaults(func=run, writes=lambda args: args.out)


def run(args: argparse.Namespace) -> int:
    from gazedrive.train.dagger import dagger

    config = config_from_args(DaggerConfig, args)
    state = dagger(args.run, args.out, config, progress=not args.no_progress, ray=args.ray)
    for r in state["rounds"]:
        curve = r.get("curve") or {}
        print(
            f"round {r['round']} (β {r['beta']:.3g}): validation reward "
            f"{curve.get('reward', float('nan')):.1f}, laps {curve.get('laps_finished', '-')}"
            f"/{curve.get('tracks', '-')}{_seconds_text(r.get('seconds'))}"
        )
    print(
        f"{args.out}: round {state['picked']}'s driver ({config.pick} of the rounds; a run "
        "folder for evaluate / drive --model)"
    )
    return 0


def _seconds_text(seconds: dict | None) -> str:
    """ "; drive 12.3 s, train 20.1 s, curve 5.0 s": where the round's time went (rounds
    written before dagger.json kept it: nothing)."""
    if not seconds:
        return ""
    return "; " + ", ".join(f"{part} {value:.1f} s" for part, value in seconds.items())
