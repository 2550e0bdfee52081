"""The ``gazedrive`` command: one verb per pipeline stage.

Each verb lives in its own module under ``gazedrive.cli`` with a ``register(subparsers)``
function, so a stage's options sit beside the code that uses them.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence

from gazedrive import __version__
from gazedrive.errors import GazedriveError

# `gazedrive --help` lists the verbs in pipeline order; any other verb module follows.
VERB_ORDER = (
    "collect",
    "info",
    "check",
    "view",
    "drive",
    "gaze",
    "sync",
    "salmaps",
    "train",
    "dagger",
    "evaluate",
    "report",
    "reproduce",
    "study",
    "export",
)


def verb_modules() -> list[str]:
    """Every module of this package that defines ``register``, in pipeline order."""
    names = [
        m.name
        for m in pkgutil.iter_modules(__path__)
        if m.name not in ("common", "options", "__main__")
    ]
    return sorted(names, key=lambda n: (VERB_ORDER.index(n) if n in VERB_ORDER else 99, n))


DESCRIPTION = """\
Attention-guided behavioral cloning for autonomous driving.

Pipeline (each verb reads the folder the previous one wrote):
  collect  → gaze synth | gaze import-ogama | import-prolab | import-eyelink | record-tobii
  | drive --human → sync → salmaps → train roadsal | driver | autotasksal | salfcn → dagger
  → evaluate → report
`gazedrive reproduce` runs all of it with defaults; `gazedrive study fusion` compares the
ways attention can enter a driver.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gazedrive",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"gazedrive {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    for name in verb_modules():
        module = importlib.import_module(f"gazedrive.cli.{name}")
        if hasattr(module, "register"):
            module.register(sub)
    _mark_parsers(parser)
    return parser


def _mark_parsers(parser: argparse.ArgumentParser) -> None:
    """Every verb's (and subcommand's) parser records itself in the namespace it fills, so an
    unknown option is reported with that verb's usage, not the top level's."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                child.set_defaults(_parser=child)
                _mark_parsers(child)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        getattr(args, "_parser", parser).error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        return int(args.func(args) or 0)
    except GazedriveError as exc:
        print(f"gazedrive {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gazedrive {args.verb}: interrupted; finished outputs are kept", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `gazedrive info DS | head`: the reader left; no traceback
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python flushes stdout at exit: not to the pipe
        return 141  # 128 + SIGPIPE, as a shell reports it


if __name__ == "__main__":
    sys.exit(main())
