"""``gazedrive train roadsal | driver | autotasksal``: fit RoadSal, a driver, or Net1.

Also runnable as ``python -m gazedrive.cli.train ...`` (the form torchrun's ``-m`` needs).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from gazedrive.cli.arguments import add_no_progress, add_resume_overwrite, verb_parser
from gazedrive.cli.config_options import add_config_options, exposed_fields, given_options

EPILOG = """\
examples:
  gazedrive train roadsal --data DS --out runs/roadsal                 # paper: SGD 1e-3, batch 300
  gazedrive train driver  --data DS --input raw --out runs/model1      # Model1 (also Net2)
  gazedrive train driver  --data DS --input roadsal --roadsal runs/roadsal --out runs/model2
  gazedrive train autotasksal --data DS --net2 runs/model1 --out runs/net1
  gazedrive train driver  --data DS --input autotasksal --net1 runs/net1 --out runs/model3
  gazedrive train driver  --data DS --speed-input --out runs/model1s  # Model1 given the speed
  gazedrive train driver  --out runs/model1 --resume                   # continue after a kill
  torchrun --standalone --nproc-per-node 2 -m gazedrive.cli train driver --data DS --out runs/m1

Episodes of the "test" split are never read. The other episodes are split 80/20 (by
episode, --split-seed) into fit and validation. Each epoch writes a checkpoint, the best
validation weights (weights.safetensors) and a line of metrics.jsonl to the run folder.
"""


TASK_HELP = {
    "roadsal": "supervised attention from saliency maps (cosine loss, eq. 2)",
    "driver": "behavioral cloning: steer, gas, brake (MSE, eq. 4)",
    "autotasksal": "Net1 against a frozen Net2: λ1·LOSS1 + λ2·LOSS2 (eq. 5)",
    "salfcn": "beyond the paper: a fully convolutional saliency model with a learned centre "
    "prior (KLD − CC)",
}
# TrainConfig fields that are not options (the subcommand; set by torchrun), and the flag
# names that are not the field's own. Which task a field belongs to is its "tasks" metadata.
EXCLUDE = ("task", "world_size")
FLAGS = {"include_aug": {"flag": "--no-aug"}}


def register(sub: argparse._SubParsersAction) -> None:
    from gazedrive.train.config import TrainConfig
    from gazedrive.train.defaults import TASK_DEFAULTS, TASKS

    p = verb_parser(
        sub,
        "train",
        help="train RoadSal, a driver (Model1/2/3), AutoTaskSal's Net1 or SalFCN",
        description="Fit RoadSal (section 2.3), a driver (Model1/2/3, section 4), AutoTaskSal's "
        "Net1 (section 3) or SalFCN (beyond the paper) into a run folder.",
        epilog=EPILOG,
    )
    tasks = p.add_subparsers(dest="task", metavar="TASK", required=True)
    for task in TASKS:
        t = verb_parser(
            tasks, task, help=TASK_HELP[task], description=TASK_HELP[task], epilog=EPILOG
        )
        t.add_argument("--out", required=True, help="run folder to write")
        add_config_options(
            t, TrainConfig, exclude=EXCLUDE, options=FLAGS, defaults=TASK_DEFAULTS[task], task=task
        )
        add_resume_overwrite(
            t,
            resume="continue from the run's newest checkpoint (needs only --out)",
            overwrite="replace an existing run in --out",
        )
        add_no_progress(t, help="hide progress bars")
        t.set_defaults(func=run, writes=lambda args: args.out)


def run(args: argparse.Namespace) -> int:
    from gazedrive.errors import GazedriveError
    from gazedrive.train import distributed
    from gazedrive.train.config import TrainConfig, resolve_config
    from gazedrive.train.loop import CONFIG_FILE, fit

    given = given_options(TrainConfig, args)
    if args.resume and (Path(args.out) / CONFIG_FILE).is_file():
        given = {**_saved_options(Path(args.out) / CONFIG_FILE), **given}
    if not given.get("data"):
        if args.resume:  # --resume alone reads everything from the run it continues
            raise GazedriveError(
                f"{Path(args.out) / CONFIG_FILE}: no run to resume there; start one with "
                "--data DIR (a dataset folder from `gazedrive collect`)"
            )
        raise GazedriveError("--data DIR is required (a dataset folder from `gazedrive collect`)")
    data = given.pop("data")
    ctx = distributed.init()
    try:
        try:
            config = resolve_config(args.task, data, **given)
        except ValueError as exc:
            raise GazedriveError(f"train {args.task}: {exc}") from exc
        rows = fit(
            config,
            args.out,
            resume=args.resume,
            overwrite=args.overwrite,
            progress=not args.no_progress,
            ctx=ctx,
        )
    finally:
        distributed.shutdown(ctx)
    if ctx.is_main:
        best = min(rows, key=lambda r: r["val_loss"])
        print(
            f"{args.out}: {len(rows) - 1} epochs, best val_loss {best['val_loss']:.5g} at epoch "
            f"{best['epoch']} (start {rows[0]['val_loss']:.5g})"
        )
    return 0


def _saved_options(path: Path) -> dict[str, Any]:
    """The options a run was started with, so `--resume` needs only --out."""
    from gazedrive.io import read_json
    from gazedrive.train.config import TrainConfig

    saved = read_json(path, "a run's config")
    keys = {f.name for f in exposed_fields(TrainConfig, exclude=EXCLUDE)}
    return {k: v for k, v in saved.items() if k in keys and v is not None}


def main(argv: list[str] | None = None) -> int:
    from gazedrive.cli import main as cli_main

    return cli_main(["train", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
