"""The ``gazedrive`` command: one verb per pipeline stage.

Each verb lives in its own module under ``gazedrive.cli`` with a ``register(subparsers)``
function, so a stage's options sit beside the code that uses them.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import os
import pkgutil
import shutil
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

from gazedrive import __version__
from gazedrive.errors import GazedriveError
from gazedrive.locks import FolderLock
from gazedrive.parallel import interrupt_or_defer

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
        if m.name not in ("arguments", "config_options", "__main__")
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


def verb_module(argv: Sequence[str]) -> str | None:
    """The module of the verb ``argv`` names (its first word: ``export-lerobot`` →
    ``export_lerobot``), or None when it names none (``--help``, a misspelt verb)."""
    if not argv or argv[0].startswith("-"):
        return None
    name = argv[0].replace("-", "_")
    return name if name in verb_modules() else None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The command line of every verb, or with ``only`` (a verb module's name) of that one
    verb: a verb's module imports what its options are built from (the training configs
    bring torch, the study scipy), about a second a start that `gazedrive collect`, `info`
    or a refusal need not pay."""
    parser = argparse.ArgumentParser(
        prog="gazedrive",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"gazedrive {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    for name in [only] if only else verb_modules():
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


class Terminated(KeyboardInterrupt):
    """SIGTERM (a batch scheduler's stop, `kill`), raised where Ctrl-C's KeyboardInterrupt
    would be, so every clean-up that Ctrl-C runs (workers ended, Ray tasks cancelled, no
    half-written file, the folder's lock released) runs for it too."""


def _terminate() -> None:
    raise Terminated()


def _raise_terminated(signum: int, frame: object) -> None:
    # Not while a pool hands jobs to workers it is starting (gazedrive.parallel): then at
    # the end of the hand-over.
    interrupt_or_defer(_terminate)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM → :class:`Terminated` while a verb runs (main thread only: Python handles
    signals there), the previous handler restored after it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def disk_full(exc: BaseException) -> OSError | None:
    """The ENOSPC error behind ``exc`` (itself, or what it was raised from), if any: a
    worker's, a writer's, or one a library wrapped in its own exception."""
    seen = 0
    while exc is not None and seen < 20:
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            return exc
        exc, seen = exc.__cause__ or exc.__context__, seen + 1
    return None


def disk_full_message(error: OSError, folder: str | None) -> str:
    """One line: where the disk filled, how much is free there now, how to go on."""
    where = Path(error.filename or folder or ".")
    probe = next((p for p in (where, *where.parents) if p.exists()), Path("."))
    free = shutil.disk_usage(probe).free
    return (
        f"{where}: no space left on the device ({free / 2**20:.1f} MiB free there now); what "
        "was complete is kept. Free some space, then run the same command again: it resumes "
        "(collect and train with --resume)"
    )


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(verb_module(argv))
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        getattr(args, "_parser", parser).error(f"unrecognized arguments: {' '.join(unknown)}")
    # A verb that writes a folder names it (`writes`): one writer per folder (gazedrive.locks).
    writes = getattr(args, "writes", None)
    folder = writes(args) if writes is not None else None
    if os.environ.get("RANK", "0") != "0":
        folder = None  # torchrun's other ranks: rank 0 writes the run and holds its lock
    try:
        with sigterm_as_interrupt(), FolderLock(folder) if folder else contextlib.nullcontext():
            return int(args.func(args) or 0)
    except GazedriveError as exc:
        print(f"gazedrive {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `gazedrive info DS | head`: the reader left; no traceback
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python flushes stdout at exit: not to the pipe
        return 141  # 128 + SIGPIPE, as a shell reports it
    except Exception as exc:  # a full disk anywhere, even deep in a worker: one line too
        full = disk_full(exc)
        if full is None:
            raise
        print(f"gazedrive {args.verb}: error: {disk_full_message(full, folder)}", file=sys.stderr)
        return 2
    except Terminated:
        print(
            f"gazedrive {args.verb}: terminated (SIGTERM); finished outputs are kept, and "
            "running it again resumes where the verb resumes",
            file=sys.stderr,
        )
        return 143  # 128 + SIGTERM, as a shell reports it
    except KeyboardInterrupt:
        print(f"gazedrive {args.verb}: interrupted; finished outputs are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
