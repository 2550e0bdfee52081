"""``gazedrive reproduce``: the whole paper, from an empty folder to a report."""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import add_ray, positive_int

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
  default  10 episodes, 3 seeds, Model1's driving section on seed 0 (15–17 minutes on 2 cores)
  paper    the paper's sizes: about 28,000 saliency frames, RoadSal batch 300, 3 seeds,
           the driving section for 3 seeds × 3 models (hours)

examples:
  gazedrive reproduce --scale quick --out runs/quick
  gazedrive reproduce --out runs/repro            # default scale
  gazedrive reproduce --out runs/repro --workers 8  # 8 simulator processes, same results
  gazedrive reproduce --out runs/repro --driving-models model1,model2,model3
      # the same run with the attention drivers' driving section too (~8 minutes more);
      # a finished run keeps its stages and adds only the new drivers' and those after
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run the whole pipeline end to end with defaults (resumable)",
        description="Reproduce the paper end to end on the embedded simulator.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scale",
        choices=("test", "quick", "default", "paper"),
        default="default",
        help="how big a reproduction: data, epochs, seeds, tracks (below; default: default)",
    )
    p.add_argument("--out", default="runs/repro", help="output folder (default runs/repro)")
    p.add_argument(
        "--camera",
        choices=("top", "hood"),
        help="the camera every stage sees (default hood, the first-person view; top is "
        "CarRacing's own chase view)",
    )
    p.add_argument(
        "--driving-models",
        type=_models,
        metavar="M[,M...]",
        help="the Table 1 drivers the driving section trains with the speed and improves "
        "with DAgger: some of model1, model2, model3 (default: the scale's; model1 at "
        "quick and default, all three at paper)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        metavar="N",
        help="simulator processes for collect, DAgger's drives and the closed loop; a speed "
        "setting only (the same results with any count, and a run resumed with another "
        "count redoes nothing). Default: the cores this process may use",
    )
    add_ray(p)
    p.set_defaults(func=run, writes=lambda args: args.out)


def _models(text: str) -> tuple[str, ...]:
    from gazedrive.reproduce.scales import driving_models

    try:
        return driving_models([m.strip() for m in text.split(",") if m.strip()])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{exc} (comma-separated)") from None


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from gazedrive.reproduce.pipeline import reproduce
    from gazedrive.reproduce.scales import SCALES

    scale = SCALES[args.scale]
    if args.camera:
        scale = dataclasses.replace(scale, camera=args.camera)
    if args.driving_models:
        scale = dataclasses.replace(scale, driving_models=args.driving_models)
    if args.workers:
        scale = dataclasses.replace(scale, workers=args.workers)
    timings = reproduce(scale, args.out, ray=args.ray)
    total = sum(t["seconds"] for t in timings.values())
    print(
        f"{args.out}: done ({total:.0f} s of stage time over all sittings, per stage in "
        f"{args.out}/timings.json); report: {args.out}/report/report.html"
    )
    return 0
