"""``gazedrive report RUN_DIR``: report.md and a self-contained report.html."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="write report.md and a self-contained report.html with figures",
        description="Build the report of an evaluated reproduction folder: Table 1 beside the "
        "paper's, MSE and closed-loop bars with CIs, training curves, attention overlays and "
        "an automatic summary of what holds.",
    )
    p.add_argument("run_dir", help="folder evaluated by `gazedrive evaluate`")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gazedrive.report.build import build_report

    path = build_report(args.run_dir)
    print(f"wrote {path} and {path.with_suffix('.md')}")
    return 0
