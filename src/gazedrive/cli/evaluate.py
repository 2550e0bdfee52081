"""``gazedrive evaluate RUN_DIR``: Table 1, saliency metrics and closed-loop driving."""

from __future__ import annotations

import argparse
from pathlib import Path

from gazedrive.cli.arguments import add_ray, verb_parser
from gazedrive.cli.config_options import add_config_options, config_from_args, given_options
from gazedrive.errors import GazedriveError

EPILOG = """\
RUN_DIR is a reproduction folder: data/ (collect → salmaps) and runs/seed_<s>/ holding
roadsal, model1, net1, model2, model3 and salfcn runs, and the driving section's
model<k>_dagger runs (what `gazedrive reproduce` writes; train your own runs into the same
layout to evaluate them). Writes RUN_DIR/eval/results.json and RUN_DIR/eval/samples.npz;
`gazedrive report RUN_DIR` turns them into a report. In a folder `reproduce` wrote, the
closed loop's tracks and steps default to that run's scale (RUN_DIR/reproduce.json), so
evaluating it again gives the reproduction's numbers; the options override them.

examples:
  gazedrive evaluate runs/repro
  gazedrive evaluate runs/repro --tracks 10 --workers 2
  gazedrive evaluate runs/repro --driving-tracks 100 --ray auto   # closed loop on Ray
"""

# The shorter names this verb has always used.
FLAGS = {"closed_loop_tracks": {"flag": "--tracks"}, "closed_loop_steps": {"flag": "--max-steps"}}


def register(sub: argparse._SubParsersAction) -> None:
    from gazedrive.eval.evaluate import EvaluateConfig

    p = verb_parser(
        sub,
        "evaluate",
        help="offline MSE (Table 1), saliency metrics and closed-loop driving, over seeds",
        description="Evaluate every trained model of a reproduction folder.",
        epilog=EPILOG,
    )
    p.add_argument("run_dir", help="reproduction folder (data/ and runs/)")
    add_config_options(p, EvaluateConfig, exclude=("samples",), options=FLAGS)
    add_ray(p)
    p.set_defaults(func=run, writes=lambda args: f"{args.run_dir}/eval")


def run(args: argparse.Namespace) -> int:
    from gazedrive.eval.evaluate import EvaluateConfig, evaluate_all

    sizes = _reproduction_sizes(Path(args.run_dir))
    given = given_options(EvaluateConfig, args)
    config = config_from_args(
        EvaluateConfig, args, **{k: v for k, v in sizes.items() if k not in given}
    )
    if sizes:
        print(
            f"closed loop at the reproduction's scale: {config.closed_loop_tracks} tracks "
            f"({config.driving_tracks} for the driving section), ≤ {config.closed_loop_steps} "
            f"steps (from {Path(args.run_dir) / 'reproduce.json'}; options override)"
        )
    results = evaluate_all(args.run_dir, config, ray=args.ray)
    for name, row in results["offline"]["table"].items():
        ci = row["ci"]["mean"]
        print(f"{name}: offline MSE {ci['mean']:.5f} [{ci['low']:.5f}, {ci['high']:.5f}]")
    print(f"wrote {args.run_dir}/eval/results.json")
    return 0


def _reproduction_sizes(root: Path) -> dict[str, int]:
    """The closed-loop sizes of the scale a `reproduce` run was made with; {} elsewhere."""
    from gazedrive.io import read_json
    from gazedrive.reproduce.scales import evaluation_sizes

    path = root / "reproduce.json"
    if not path.is_file():
        return {}
    scale = read_json(path, "a reproduction's settings").get("scale")
    if not isinstance(scale, dict):
        raise GazedriveError(f"{path}: field 'scale' is missing; expected the scale's settings")
    return evaluation_sizes(scale)
