"""The ``gazedrive`` command: one verb per pipeline stage.

Each verb lives in its own module under ``gazedrive.cli`` with a ``register(subparsers)``
function, so a stage's options sit beside the code that uses them.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from gazedrive import __version__
from gazedrive.errors import GazedriveError

# Order here is the order `gazedrive --help` lists the verbs: the pipeline's order.
VERB_MODULES = ("collect", "info")

DESCRIPTION = """\
Attention-guided behavioral cloning for autonomous driving.

Pipeline (each verb reads the folder the previous one wrote):
  collect  → gaze synth | gaze import-ogama | gaze record-tobii | drive --human
  → sync → salmaps → train roadsal | driver | autotasksal → evaluate → report
`gazedrive reproduce` runs all of it with defaults.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gazedrive",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"gazedrive {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    for name in VERB_MODULES:
        importlib.import_module(f"gazedrive.cli.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except GazedriveError as exc:
        print(f"gazedrive {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gazedrive {args.verb}: interrupted; finished outputs are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
