"""``gazedrive reproduce``: the whole paper, from an empty folder (or a user's dataset) to a report."""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import add_ray, positive_int
from gazedrive.sim.oracles import ORACLES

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

your own recordings (--data DS): every stage after collect on a gazedrive dataset you
recorded or imported (drive --human, collect, gaze import-*, gaze record-tobii). DS is not
written to: OUT/data links its files. Its gaze is used where every episode has a stream
(--gaze dataset), the synthetic model's where none has (--gaze synthetic); gaze on only some
episodes is refused, naming them. The test episodes are the dataset's (every fifth), or
--test-episodes. The camera is the dataset's. The report says the gaze source and how many
frames had valid gaze; for a person's drives, Table 1 scores the models against the
person's actions, and against the oracle's action for the same state beside them.

examples:
  gazedrive reproduce --scale quick --out runs/quick
  gazedrive reproduce --out runs/repro            # default scale
  gazedrive reproduce --out runs/repro --workers 8  # 8 simulator processes, same results
  gazedrive reproduce --data runs/me --test-episodes 4,9 --out runs/me_repro
      # a lab's own drives (drive --human) with their recorded gaze
  gazedrive reproduce --out runs/repro --driving-models model1,model2,model3
      # the same run with the attention drivers' driving section too (~8 minutes more);
      # a finished run keeps its stages and adds only the new drivers' and those after
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run the whole pipeline end to end with defaults (resumable)",
        description="Reproduce the paper end to end on the embedded simulator, or run every "
        "stage after collection on your own dataset (--data DS).",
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
        "--data",
        metavar="DS",
        help="reproduce from your own dataset DS instead of collecting one (above; the "
        "scale still sets seeds, epochs and tracks)",
    )
    p.add_argument(
        "--gaze",
        choices=("auto", "dataset", "synthetic"),
        help="--data: whose gaze the saliency stages learn: the dataset's streams, or the "
        "synthetic model's (default auto: the dataset's if it has any)",
    )
    p.add_argument(
        "--test-episodes",
        type=_episodes,
        metavar="I[,J...]",
        help="--data: the held-out episodes Table 1 scores (default: the dataset's test "
        "split, every fifth episode)",
    )
    p.add_argument(
        "--camera",
        choices=("top", "hood"),
        help="the camera every stage sees (default hood, the first-person view; top is "
        "CarRacing's own chase view)",
    )
    p.add_argument(
        "--oracle",
        choices=ORACLES,
        help="the expert that drives the collected data and labels DAgger's drives (default "
        "racing; pursuit, the centre-line follower, continues a reproduction made before "
        "2026-12-20); a user's --data keeps the oracle its collect config names",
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


def _episodes(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected episode indices, comma-separated (e.g. 4,9)"
        ) from None
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected episode indices ≥ 0 (e.g. 4,9)")
    return values


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import sys

    from gazedrive.errors import GazedriveError
    from gazedrive.reproduce.pipeline import reproduce
    from gazedrive.reproduce.scales import SCALES

    scale = SCALES[args.scale]
    user = None
    if args.data is None:
        for flag, given in (("--gaze", args.gaze), ("--test-episodes", args.test_episodes)):
            if given is not None:
                raise GazedriveError(f"{flag} is for --data DS (a dataset of your own)")
    else:
        if args.oracle:
            raise GazedriveError(
                f"--oracle is for collected data; {args.data} keeps the oracle its collect "
                "config names (for DAgger's labels and the oracle row)"
            )
        from gazedrive.data.info import DatasetInfo
        from gazedrive.reproduce.user_data import held_out_tracks_driven, plan_user_data

        user = plan_user_data(args.data, args.gaze or "auto", args.test_episodes)
        seen = held_out_tracks_driven(user)
        if seen:
            print(
                f"note: episode(s) {', '.join(map(str, seen))} of {args.data} drove track seeds "
                "the closed loop holds out (900000 and up): those tracks are not unseen by "
                "the drivers, so their closed-loop scores flatter them",
                file=sys.stderr,
            )
        camera = DatasetInfo.read(user.source).camera
        if args.camera and args.camera != camera:
            raise GazedriveError(
                f"--camera {args.camera}: {args.data} was recorded through the {camera} "
                "camera, and every stage sees the dataset's camera"
            )
        scale = dataclasses.replace(scale, camera=camera)
        print(f"data: {user.source} (gaze: {user.gaze})")
    if args.camera:
        scale = dataclasses.replace(scale, camera=args.camera)
    if args.oracle:
        scale = dataclasses.replace(scale, oracle=args.oracle)
    if args.driving_models:
        scale = dataclasses.replace(scale, driving_models=args.driving_models)
    if args.workers:
        scale = dataclasses.replace(scale, workers=args.workers)
    timings = reproduce(scale, args.out, ray=args.ray, user=user)
    total = sum(t["seconds"] for t in timings.values())
    print(
        f"{args.out}: done ({total:.0f} s of stage time over all sittings, per stage in "
        f"{args.out}/timings.json); report: {args.out}/report/report.html"
    )
    return 0
