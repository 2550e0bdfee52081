"""``gazedrive study fusion RUN_DIR --out OUT``: how should attention enter a driver?"""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import add_no_progress, verb_parser
from gazedrive.cli.config_options import add_config_options, config_from_args
from gazedrive.study.fusion import FusionStudyConfig

EPILOG = """\
examples:
  gazedrive reproduce --out runs/repro                          # data, gaze, RoadSal, Net1
  gazedrive study fusion runs/repro --out runs/repro/study       # every variant, 5 seeds
  gazedrive study fusion runs/repro --out runs/s --seeds 3 --fusions floor two-stream
  gazedrive study fusion runs/repro --maps roadsal gaze          # + the perfect-gaze bound
  gazedrive study fusion runs/repro --out runs/repro/study       # after a kill: resumes
  gazedrive study fusion runs/repro --out runs/repro/study --tracks 50  # redrives, no training
  gazedrive study fusion runs/repro --out runs/d --dagger --fusions multiply --seeds 3
  gazedrive study fusion runs/repro --dagger --tracks 100 --shift all --seeds 5
  gazedrive study fusion runs/repro --out runs/d --dagger --tracks 100 --shift blur colors+noise
  gazedrive study fusion runs/repro --dagger --tracks 100 --shift all --shift-tracks 20
  gazedrive study fusion runs/repro --dagger --tracks 100 --seeds 5 --ray auto  # a cluster

Trains Model1 and one driver per fusion variant (multiply = the paper's Model2 with
--maps roadsal, floor, channel, two-stream with each of --maps: the reproduction's RoadSal
or Net1, or gaze, the true gaze map, which in closed loop is the synthetic driver's map of
the true state: the perfect-gaze upper bound; coverage-loss, gaze-dropout and gaze-reg with
the true gaze maps, used in training only) on
RUN_DIR/data, over the same seeds and data order; evaluates each offline (eq. 6 on the test
episodes) and in closed loop on the held-out tracks; writes OUT/study.json and the table
OUT/study.md: mean and 95 % t interval over seeds, CarRacing's mean ± std over every drive,
and the paired difference to Model1, called better or worse by its paired t p-value
Holm–Bonferroni-corrected over every comparison of the table.

--dagger improves every run after training with DAgger as the reproduction's driving
section runs it (RUN_DIR/runs/seed_0/model1_dagger/dagger.json's settings, else those of
RUN_DIR/reproduce.json's scale, else DAgger's defaults; the training seed picks the DAgger
tracks, so the variants of one seed drive the same ones), in OUT/seed_<s>/<variant>/dagger/,
and evaluates the DAgger'd driver. It costs a DAgger run per training run: each round
drives its tracks and fine-tunes on the whole aggregated data (at the default scale 3
rounds × 6 drives of ≤ 1000 steps, and fine-tuning passes over up to 2.5× the frames the
3 training epochs pass over), and the disk for each run's DAgger frames (its dagger/data
holds the base episodes as hard links, its own drives as files). --seeds ≤ 40 with it
(DAgger's seed range).

--shift drives every run again on the same held-out tracks under each visual shift
(gazedrive.sim.shifts; no retraining) after every run's clean evaluation: reward and laps
under each, the drop from clean paired by seed and track, and each variant − Model1 under
it. Each shift costs as many drives as the clean evaluation; --shift-tracks N drives the
shifts on the first N of the --tracks only (paired with those tracks' clean drives).
Runs go variant by variant (Model1 over every seed first), so a partial table compares
whole variants. study.md is rewritten after every run (a partial table says how many runs it holds).
`gazedrive report RUN_DIR` includes the tables when OUT is RUN_DIR/study.
A rerun of OUT may add rows, seeds and shifts or change --tracks / --max-steps /
--shift-tracks / --workers; other training settings (--epochs, --batch-size,
--no-speed-input, --dagger on or off, RUN_DIR) are refused.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = verb_parser(
        sub,
        "study",
        help="studies beyond the paper (fusion: how attention enters a driver)",
        description="Studies that train and evaluate many drivers on one reproduction.",
        epilog=EPILOG,
    )
    studies = p.add_subparsers(dest="study", metavar="STUDY", required=True)
    f = verb_parser(
        studies,
        "fusion",
        help="every way of fusing the map into the driver, over seeds, against Model1",
        description="The fusion study: multiply, floor, channel, two-stream, coverage-loss, "
        "gaze-dropout, gaze-reg against Model1, offline and in closed loop.",
        epilog=EPILOG,
    )
    f.add_argument("root", metavar="RUN_DIR", help="a reproduction folder (gazedrive reproduce)")
    f.add_argument("--out", help="study folder (default RUN_DIR/study; resumed if it exists)")
    add_config_options(f, FusionStudyConfig)
    f.add_argument(
        "--ray",
        metavar="auto|ADDRESS|local",
        help="run whole runs (train → DAgger → evaluate) as tasks on a Ray cluster, each "
        "given --workers CPUs for its training threads and drive processes: the study "
        "scales with the nodes, the numbers are those of the runs done here one after the "
        "other. auto: the cluster this machine joined with `ray start`; an address "
        "(HOST:PORT or ray://HOST:10001); local: a fresh Ray on this machine. Needs "
        "pip install 'gazedrive[ray]', gazedrive on every node and RUN_DIR and OUT on a "
        "filesystem every node shares",
    )
    add_no_progress(f)
    f.set_defaults(func=run, writes=lambda args: args.out or f"{args.root}/study")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gazedrive.study.fusion import study_fusion

    config = config_from_args(FusionStudyConfig, args)
    out = Path(args.out) if args.out else Path(args.root) / "study"
    study_fusion(args.root, out, config, progress=not args.no_progress, ray=args.ray)
    print((out / "study.md").read_text(), end="")
    print(f"{out}: study.json, study.md and one run folder per seed and variant")
    return 0
