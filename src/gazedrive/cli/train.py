"""``gazedrive train roadsal | driver | autotasksal``: fit RoadSal, a driver, or Net1.

Also runnable as ``python -m gazedrive.cli.train ...`` (the form torchrun's ``-m`` needs).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from gazedrive.cli.common import positive_int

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


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", help="dataset folder (from `gazedrive collect`)")
    p.add_argument("--out", required=True, help="run folder to write")
    p.add_argument("--epochs", type=positive_int, help="epochs (roadsal/driver 20, autotasksal 10)")
    p.add_argument(
        "--batch-size",
        type=positive_int,
        help="global batch, split across ranks (roadsal 300, else 64)",
    )
    p.add_argument("--lr", type=float, help="learning rate (1e-3)")
    p.add_argument(
        "--optimizer", choices=("keras_sgd", "adam"), help="roadsal keras_sgd, else adam"
    )
    p.add_argument("--momentum", type=float, help="keras_sgd momentum (0.9)")
    p.add_argument("--decay", type=float, help="keras_sgd time decay: lr/(1+decay·step) (0.005)")
    p.add_argument("--seed", type=int, help="seed of the initial weights and batch order (0)")
    p.add_argument(
        "--val-fraction", type=float, help="share of non-test episodes for validation (0.2)"
    )
    p.add_argument(
        "--split-seed", type=int, help="seed of the episode split (0; keep it fixed across models)"
    )
    p.add_argument(
        "--precision",
        choices=("auto", "fp32", "bf16"),
        help="auto: bf16 compute with fp32 master weights where the CPU has native bf16 "
        "and it was validated (RoadSal), else fp32",
    )
    p.add_argument(
        "--threads", type=positive_int, help="torch threads (default: torch's; torchrun sets 1)"
    )
    p.add_argument("--eval-batch-size", type=positive_int, help="validation batch (500)")
    p.add_argument(
        "--no-channels-last",
        dest="channels_last",
        action="store_const",
        const=False,
        help="keep NCHW memory layout (slower on CPU)",
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--resume", action="store_true", help="continue from the run's newest checkpoint"
    )
    mode.add_argument("--overwrite", action="store_true", help="replace an existing run in --out")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=run)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train RoadSal, a driver (Model1/2/3) or AutoTaskSal's Net1",
        description="Fit RoadSal (section 2.3), a driver (Model1/2/3, section 4) or AutoTaskSal's Net1 (section 3) into a run folder.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    tasks = p.add_subparsers(dest="task", metavar="TASK", required=True)
    r = tasks.add_parser(
        "roadsal",
        help="supervised attention from saliency maps (cosine loss, eq. 2)",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(r)
    r.add_argument("--salmaps", help="salmaps/<hash> folder (hash or prefix; default: the newest)")
    r.add_argument(
        "--no-aug",
        dest="include_aug",
        action="store_const",
        const=False,
        help="leave out the central-bias corner crops (section 2.2)",
    )
    d = tasks.add_parser(
        "driver",
        help="behavioral cloning: steer, gas, brake (MSE, eq. 4)",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(d)
    d.add_argument(
        "--input",
        choices=("raw", "roadsal", "autotasksal"),
        help="raw frames (Model1), × RoadSal map (Model2), × Net1 map (Model3)",
    )
    d.add_argument("--roadsal", help="RoadSal run folder (--input roadsal)")
    d.add_argument("--net1", help="AutoTaskSal run folder (--input autotasksal)")
    d.add_argument(
        "--roadsal-floor",
        type=float,
        help="Model2: multiply by floor + (1 − floor)·map, the map ÷ its max (default 0: the "
        "paper's pure product, which blanks all but the salient blob; 0.25 keeps some context)",
    )
    d.add_argument(
        "--speed-input",
        action="store_const",
        const=True,
        help="also give the driver the car's measured speed (a frame with the HUD masked does "
        "not show it; conditional imitation learning feeds it to the FC part)",
    )
    d.add_argument(
        "--speed-head",
        action="store_const",
        const=True,
        help="auxiliary head predicting the speed from the image features (against inertia)",
    )
    d.add_argument("--speed-loss-weight", type=float, help="weight of the speed head's loss (0.1)")
    d.add_argument("--init", help="start from this driver run's weights (same architecture)")
    a = tasks.add_parser(
        "autotasksal",
        help="Net1 against a frozen Net2: λ1·LOSS1 + λ2·LOSS2 (eq. 5)",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(a)
    a.add_argument("--net2", help="trained Model1 run folder (frozen Net2)")
    a.add_argument(
        "--lambda1", type=float, help="weight of LOSS1, mean attention (default from the λ sweep)"
    )
    a.add_argument("--lambda2", type=float, help="weight of LOSS2, action MSE (1)")
    a.add_argument(
        "--loss1", choices=("mean", "mean_square"), help="eq. 3 mean (default) or mean of squares"
    )


OPTION_NAMES = (
    "data",
    "epochs",
    "batch_size",
    "lr",
    "optimizer",
    "momentum",
    "decay",
    "seed",
    "val_fraction",
    "split_seed",
    "precision",
    "threads",
    "eval_batch_size",
    "channels_last",
    "salmaps",
    "include_aug",
    "input",
    "roadsal",
    "net1",
    "net2",
    "lambda1",
    "lambda2",
    "loss1",
    "roadsal_floor",
    "speed_input",
    "speed_head",
    "speed_loss_weight",
    "init",
)


def run(args: argparse.Namespace) -> int:
    from gazedrive.errors import GazedriveError
    from gazedrive.train import distributed
    from gazedrive.train.config import resolve_config
    from gazedrive.train.loop import CONFIG_FILE, fit

    given = {k: getattr(args, k) for k in OPTION_NAMES if getattr(args, k, None) is not None}
    if args.resume and (Path(args.out) / CONFIG_FILE).is_file():
        given = {**_saved_options(Path(args.out) / CONFIG_FILE), **given}
    if not given.get("data"):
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
    from gazedrive.errors import GazedriveError

    try:
        saved = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise GazedriveError(f"{path}: cannot read the run's config ({exc})") from exc
    keys = set(OPTION_NAMES) | {"world_size"}
    return {k: v for k, v in saved.items() if k in keys and k != "world_size" and v is not None}


def main(argv: list[str] | None = None) -> int:
    from gazedrive.cli import main as cli_main

    return cli_main(["train", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
