"""Argument types and option blocks the verbs share: whole numbers, output files, episode
lists, screen rectangles, NAME=VALUE pairs, and the --resume/--ray/--no-progress blocks."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from pathlib import Path

INT64_MAX = 2**63 - 1


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def positive_int(text: str) -> int:
    value = _whole(text)
    if not 0 < value <= INT64_MAX:
        raise argparse.ArgumentTypeError(f"expected a number > 0 that fits in 64 bits, got {text}")
    return value


def whole_in(low: int, high: int = INT64_MAX) -> Callable[[str], int]:
    """An argparse type: a whole number in [low, high]."""

    def parse(text: str) -> int:
        value = _whole(text)
        if not low <= value <= high:
            upper = "" if high == INT64_MAX else f", at most {high}"
            raise argparse.ArgumentTypeError(
                f"expected a whole number ≥ {low}{upper}, got {text[:30]}"
            )
        return value

    parse.__name__ = "whole number"  # argparse names the type in "invalid ... value"
    return parse


def check_output_file(path: str | Path, flag: str, suffixes: tuple[str, ...]) -> Path:
    """A file the verb will write: refused (GazedriveError, before any work) when it names a
    folder, has another suffix, or lies under a path that cannot become a folder."""
    from gazedrive.errors import GazedriveError

    path = Path(path)
    if path.is_dir():
        raise GazedriveError(
            f"{flag} {path}: is a folder; expected a file name ending {suffixes[0]}"
        )
    if path.suffix.lower() not in suffixes:
        raise GazedriveError(f"{flag} {path}: expected a file name ending {' or '.join(suffixes)}")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent  # the folders up to here are created when the file is written
    if not parent.is_dir():
        raise GazedriveError(f"{flag} {path}: cannot create its folder ({parent} is a file)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise GazedriveError(f"{flag} {path}: cannot write there ({parent} is not writable)")
    return path


def verb_parser(
    sub: argparse._SubParsersAction, name: str, *, help: str, description: str, epilog: str
) -> argparse.ArgumentParser:
    """A verb's (or a subcommand's) parser whose epilog keeps its layout (the examples)."""
    return sub.add_parser(
        name,
        help=help,
        description=description,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def add_resume_overwrite(p: argparse.ArgumentParser, resume: str, overwrite: str) -> None:
    """``--resume`` | ``--overwrite``, for a verb that writes a folder that may exist."""
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help=resume)
    mode.add_argument("--overwrite", action="store_true", help=overwrite)


def add_ray(p: argparse.ArgumentParser) -> None:
    """``--ray auto|ADDRESS|local``: the simulator jobs on a Ray cluster (gazedrive.parallel)."""
    from gazedrive.parallel import RAY_HELP

    p.add_argument("--ray", metavar="auto|ADDRESS|local", help=RAY_HELP)


def add_no_progress(p: argparse.ArgumentParser, help: str = "hide the progress bar") -> None:
    p.add_argument("--no-progress", action="store_true", help=help)


# The argument types of `gazedrive gaze`'s options: episode lists, screen rectangles, pairs.


def int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = [-1]
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(
            f"expected episode numbers ≥ 0 like 0,1,4, got {text[:40]!r}"
        )
    return values


def rect(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or values[2] <= 0 or values[3] <= 0:
        raise argparse.ArgumentTypeError(f"expected LEFT,TOP,WIDTH,HEIGHT in pixels, got {text!r}")
    return values


def pair(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value.strip()


def episode_map(pairs: list[tuple[str, str]] | None, what: str, key: type = str) -> dict:
    """``--map`` pairs as {KEY: EPISODE}. A key given twice is refused: a dict would keep the
    last, and the recording would silently go to one of the two episodes asked for."""
    from gazedrive.errors import GazedriveError

    found: dict = {}
    for k, v in pairs or []:
        try:
            k_value, episode = key(k), int(v)
        except ValueError:
            kind = "whole numbers" if key is int else "a whole episode number"
            raise GazedriveError(
                f"--map {k}={v}: expected {what.upper()}=EPISODE with {kind}, e.g. --map 1=0"
            ) from None
        if k_value in found:
            raise GazedriveError(
                f"--map: {what} {k} is mapped twice ({found[k_value]} and {episode}); "
                f"expected one episode per {what}"
            )
        found[k_value] = episode
    return found
