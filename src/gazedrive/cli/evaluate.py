"""``gazedrive evaluate RUN_DIR``: Table 1, saliency metrics and closed-loop driving."""

from __future__ import annotations

import argparse

from gazedrive.cli.common import positive_int

EPILOG = """\
RUN_DIR is a reproduction folder: data/ (collect → salmaps) and runs/seed_<s>/ holding
roadsal, model1, net1, model2, model3 runs (what `gazedrive reproduce` writes; train your
own runs into the same layout to evaluate them). Writes RUN_DIR/eval/results.json and
RUN_DIR/eval/samples.npz; `gazedrive report RUN_DIR` turns them into a report.

examples:
  gazedrive evaluate runs/repro
  gazedrive evaluate runs/repro --tracks 10 --workers 2
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="offline MSE (Table 1), saliency metrics and closed-loop driving, over seeds",
        description="Evaluate every trained model of a reproduction folder.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run_dir", help="reproduction folder (data/ and runs/)")
    p.add_argument(
        "--tracks", type=positive_int, default=5, help="held-out tracks driven in closed loop (5)"
    )
    p.add_argument(
        "--max-steps", type=positive_int, default=1000, help="step limit per closed-loop drive"
    )
    p.add_argument(
        "--workers", type=positive_int, default=2, help="parallel closed-loop processes (2)"
    )
    p.add_argument(
        "--saliency-stride",
        type=positive_int,
        default=5,
        help="score every n-th held-out frame for saliency metrics (5)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gazedrive.eval.evaluate import EvaluateConfig, evaluate_all

    config = EvaluateConfig(
        closed_loop_tracks=args.tracks,
        closed_loop_steps=args.max_steps,
        workers=args.workers,
        saliency_stride=args.saliency_stride,
    )
    results = evaluate_all(args.run_dir, config)
    for name, row in results["offline"]["table"].items():
        ci = row["ci"]["mean"]
        print(f"{name}: offline MSE {ci['mean']:.5f} [{ci['low']:.5f}, {ci['high']:.5f}]")
    print(f"wrote {args.run_dir}/eval/results.json")
    return 0
