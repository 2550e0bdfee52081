"""The argument types of `gazedrive gaze`'s options: episode lists, screen rectangles, pairs."""

from __future__ import annotations

import argparse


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
