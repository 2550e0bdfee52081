"""Tobii Pro Lab export columns: names with their units, and the text numbers in the cells."""

from __future__ import annotations

import re

import numpy as np

from gazedrive.errors import GazedriveError

TIME_UNITS = {"ms": 1e-3, "μs": 1e-6, "µs": 1e-6, "us": 1e-6}
PIXEL_UNITS = ("", "dacs px", "dacspx", "px")
_UNIT = re.compile(r"^(.*?)\s*(?:\[([^\]]*)\]|\(([^)]*)\))\s*$")
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:[.,][0-9]+)?|[.,][0-9]+)")


def split_unit(name: str) -> tuple[str, str]:
    """``'Gaze point X [DACS px]'`` → ``('gaze point x', 'dacs px')`` (lower case)."""
    match = _UNIT.match(name.strip())
    if not match:
        return name.strip().lower(), ""
    return match.group(1).strip().lower(), (match.group(2) or match.group(3) or "").strip().lower()


class Header:
    """Column positions by name (any unit suffix), refusing duplicates and wrong units."""

    def __init__(self, names: list[str], where: str) -> None:
        self.names, self.where = names, where
        self.parts = [split_unit(n) for n in names]

    def find(
        self, base: str, units: tuple[str, ...] | None = None, need: bool = False
    ) -> int | None:
        """The position of column ``base`` (any case; spelled as Pro Lab does, for messages)."""
        hits = [i for i, (b, _) in enumerate(self.parts) if b == base.lower()]
        if units is not None:
            fit = [i for i in hits if self.parts[i][1] in units]
            if hits and not fit:
                raise GazedriveError(
                    f"{self.where}: column {self.names[hits[0]]!r} is not in pixels; "
                    "export the gaze point in DACS px"
                )
            hits = fit
        if len(hits) > 1:
            raise GazedriveError(f"{self.where}: column {self.names[hits[1]]!r} appears twice")
        if not hits and need:
            raise GazedriveError(f"{self.where}: missing column {base!r}")
        return hits[0] if hits else None


def time_scale(header: Header, col: int, time_unit: str) -> float:
    unit = header.parts[col][1]
    if unit:
        if unit not in TIME_UNITS:
            raise GazedriveError(
                f"{header.where}: column {header.names[col]!r} has unit {unit!r}; expected ms or μs"
            )
        return TIME_UNITS[unit]
    if not time_unit:
        raise GazedriveError(
            f"{header.where}: column {header.names[col]!r} does not say its unit; "
            "pass --time-unit ms or --time-unit us (Pro Lab's export settings say which)"
        )
    return TIME_UNITS[time_unit]


def parse_numbers(columns: dict[str, list[tuple[str, str]]], where: str) -> dict[str, np.ndarray]:
    """Text numbers (label, token) per column → float64 (NaN where empty), one decimal mark
    for the whole file."""
    marks: dict[str, tuple[str, str, str]] = {}
    for name, cells in columns.items():
        for label, token in cells:
            if token and not _NUMBER.fullmatch(token):
                raise GazedriveError(
                    f"{where}, {label}: column {name}: {token!r} is not a number "
                    "(expected digits with a decimal point or comma, such as 961 or 3,25)"
                )
            for mark in ".,":
                if mark in token and mark not in marks:
                    marks[mark] = (label, name, token)
    if len(marks) == 2:
        (la, na, ta), (lb, nb, tb) = sorted(marks.values())
        raise GazedriveError(
            f"{where}: a decimal point and a decimal comma in one file ({la}, column {na}: "
            f"{ta!r}; {lb}, column {nb}: {tb!r}); expected one locale in the whole export"
        )
    return {
        name: np.array(
            [float(t.replace(",", ".")) if t else np.nan for _, t in cells], dtype=np.float64
        )
        for name, cells in columns.items()
    }


def check_range(
    values: np.ndarray, bound: float, labels: list[str], name: str, where: str, what: str
) -> None:
    bad = ~np.isnan(values) & ~(np.abs(values) <= bound)
    if bad.any():
        i = int(np.argmax(bad))
        raise GazedriveError(
            f"{where}, {labels[i]}: column {name}: {values[i]:g} is outside the valid range "
            f"(expected {what})"
        )
