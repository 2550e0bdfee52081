"""``gazedrive reproduce``: the whole paper, from an empty folder to a report."""

from __future__ import annotations

import argparse

from gazedrive.cli.common import add_ray

EPILOG = """\
stages: collect → gaze synth → sync → salmaps → per seed: train roadsal, model1 (Net2),
net1 (AutoTaskSal), model2, model3, salfcn (seed 0 only below the paper scale) → the
driving section (per driving seed and model: the driver given the speed, then DAgger rounds
with the oracle) → evaluate (Table 1, saliency metrics, closed loop on held-out tracks) →
video (the best driver's drive, MP4) → report.
A finished stage leaves a marker in OUT/stages/, so re-running the same command after a
kill continues where it stopped.

scales:
  test     5 short episodes, 1 seed, 1 epoch, one tiny DAgger round: checks every stage runs
  quick    10 episodes, 2 seeds, a few epochs, Model1's driving section: a first look
  default  10 episodes, 3 seeds, the driving section for seed 0 × 3 models (~half an hour)
  paper    the paper's sizes: about 28,000 saliency frames, RoadSal batch 300, 3 seeds,
           the driving section for 3 seeds × 3 models (hours)

examples:
  gazedrive reproduce --scale quick --out runs/quick
  gazedrive reproduce --out runs/repro            # default scale
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run the whole pipeline end to end with defaults (resumable)",
        description="Reproduce the paper end to end on the embedded simulator.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scale", choices=("test", "quick", "default", "paper"), default="default")
    p.add_argument("--out", default="runs/repro", help="output folder (default runs/repro)")
    p.add_argument(
        "--camera",
        choices=("top", "hood"),
        help="the camera every stage sees (default hood, the first-person view; top is "
        "CarRacing's own chase view)",
    )
    add_ray(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from gazedrive.reproduce.pipeline import reproduce
    from gazedrive.reproduce.scales import SCALES

    scale = SCALES[args.scale]
    if args.camera:
        scale = dataclasses.replace(scale, camera=args.camera)
    timings = reproduce(scale, args.out, ray=args.ray)
    total = sum(t["seconds"] for t in timings.values())
    print(
        f"{args.out}: done ({total:.0f} s of stage time over all sittings, per stage in "
        f"{args.out}/timings.json); report: {args.out}/report/report.html"
    )
    return 0
