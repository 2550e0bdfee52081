"""``gazedrive report RUN_DIR``: report.md and a self-contained report.html."""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import verb_parser


def register(sub: argparse._SubParsersAction) -> None:
    p = verb_parser(
        sub,
        "report",
        help="write report.md and a self-contained report.html with figures",
        description="Build the report of an evaluated reproduction folder: Table 1 beside the "
        "paper's, MSE and closed-loop bars with CIs, training curves, attention overlays and "
        "an automatic summary of what holds.",
        epilog="""examples:
  gazedrive evaluate runs/repro && gazedrive report runs/repro
      # -> runs/repro/report/report.html (one file: figures and the best drive inline)
""",
    )
    p.add_argument("run_dir", help="folder evaluated by `gazedrive evaluate`")
    p.set_defaults(func=run, writes=lambda args: f"{args.run_dir}/report")


def run(args: argparse.Namespace) -> int:
    from gazedrive.report.build import build_report

    path = build_report(args.run_dir)
    print(f"wrote {path} and {path.with_suffix('.md')}")
    return 0
