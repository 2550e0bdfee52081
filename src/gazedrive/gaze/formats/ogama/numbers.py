"""Numbers in OGAMA exports, read as OGAMA writes them.

OGAMA formats numbers with .NET's "N4"/"N2" in the exporting machine's culture, group
separators included (en-US ``1,121.2315``, de-DE ``1.121,2315``). A file is exported in one
culture, so it is decided from all of a file's (or a database column's) numbers together;
a mix of both, or numbers that could be either, are refused with one line naming the file,
line and column. Each numeric column also has bounds (:data:`FIELDS`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from gazedrive.errors import GazedriveError

# OGAMA writes numbers with .NET's "N4"/"N2" format in the exporting machine's culture, so
# group separators appear (1,121.2315 in en-US, 1.121,2315 in de-DE). A file is exported in
# one culture: it is decided from all its numbers together, never per value.
CULTURES = {"en-US": (",", "."), "de-DE": (".", ",")}  # culture: (group, decimal) separator
NAN_SYMBOLS = frozenset({"nan", "n. def."})  # .NET's NaN in en-US / older de-DE
MAX_MS = 1e13  # |time| in ms: 300 years; beyond that float64 loses sub-ms resolution
MAX_PX = 1e5  # |screen position| or pupil size: no screen is 100,000 px wide


@dataclass(frozen=True)
class Field:
    """What a numeric column may hold: its bounds, whether NaN means 'no value'."""

    low: float
    high: float
    expected: str
    whole: bool = False
    nan_is_missing: bool = False


_TIME = Field(-MAX_MS, MAX_MS, f"a time in ms within ±{MAX_MS:.0e}")
_PIXELS = Field(-MAX_PX, MAX_PX, f"screen pixels within ±{MAX_PX:.0f}", nan_is_missing=True)
_PUPIL = Field(-MAX_PX, MAX_PX, f"a pupil size within ±{MAX_PX:.0f}", nan_is_missing=True)
FIELDS = {
    "TrialSequence": Field(0, 2**31 - 1, "a whole trial number in 0..2147483647", whole=True),
    "TrialStartTime": _TIME,
    "Time": _TIME,
    "EventTime": _TIME,
    "PupilDiaX": _PUPIL,
    "PupilDiaY": _PUPIL,
    "GazePosX": _PIXELS,
    "GazePosY": _PIXELS,
}
EXPECTED_FORMAT = "expected a number such as 1,121.2315 (en-US) or 1.121,2315 (de-DE)"


def _grammar(group: str, decimal: str) -> re.Pattern[str]:
    """Numbers .NET writes in a culture: grouped (N format) or plain (G/R, maybe exponent).
    ASCII digits only: Python's float() would also take other scripts' digits."""
    g, d = re.escape(group), re.escape(decimal)
    grouped = rf"[0-9]{{1,3}}(?:{g}[0-9]{{3}})+(?:{d}[0-9]+)?"
    plain = rf"(?:[0-9]+(?:{d}[0-9]+)?|{d}[0-9]+)(?:[eE][+-]?[0-9]+)?"
    return re.compile(rf"[+-]?(?:{grouped}|{plain})")


GRAMMARS = {name: _grammar(*seps) for name, seps in CULTURES.items()}


def _read_all(tokens: pd.Series, culture: str) -> np.ndarray:
    """Values of text ``tokens`` in ``culture``; NaN where that culture cannot have written
    one (1e999 parses, to inf: the range check names it)."""
    out = np.full(len(tokens), np.nan)
    ok = tokens.str.fullmatch(GRAMMARS[culture].pattern).fillna(False).to_numpy(bool)
    group, decimal = CULTURES[culture]
    plain = tokens[ok].str.replace(group, "", regex=False).str.replace(decimal, ".", regex=False)
    out[ok] = plain.map(float).to_numpy(np.float64)
    return out


@dataclass
class _Column:
    """One numeric column: its text tokens and their values under each culture."""

    name: str
    tokens: np.ndarray  # object: stripped text, "" where empty or given as a number
    given: np.ndarray  # float64: values stored as numbers (databases), NaN elsewhere
    missing: np.ndarray  # bool: no value (empty, NULL, or a NaN symbol where allowed)
    reads: dict[str, np.ndarray]  # culture → float64 value, NaN if unreadable

    @property
    def text(self) -> np.ndarray:
        return (self.tokens != "") & ~self.missing

    def readable(self, culture: str) -> np.ndarray:
        return ~np.isnan(self.reads[culture])


def _column(name: str, values: Sequence[Any]) -> _Column:
    series = pd.Series(values, dtype=object)
    if pd.api.types.infer_dtype(series, skipna=False) in ("string", "empty"):  # text: fast
        tokens = series.str.strip().to_numpy(object)
        given = np.full(len(tokens), np.nan)
    else:
        tokens, given = _mixed(values)
    codes, unique = pd.factorize(pd.Series(tokens, dtype=object))
    unique = pd.Series(unique, dtype=object)  # each distinct token is parsed once
    reads = {c: _read_all(unique, c)[codes] for c in CULTURES}
    is_nan = unique.str.lower().isin(NAN_SYMBOLS).to_numpy(bool)[codes]
    missing = ((tokens == "") & np.isnan(given)) | (is_nan & FIELDS[name].nan_is_missing)
    return _Column(name, tokens, given, missing, reads)


def _mixed(values: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """Database values: text tokens, and the values SQLite stored as numbers."""
    tokens = np.empty(len(values), dtype=object)
    given = np.full(len(values), np.nan)
    for i, v in enumerate(values):
        if isinstance(v, str):
            tokens[i] = v.strip()
        elif isinstance(v, int | float) and not isinstance(v, bool):
            tokens[i], given[i] = "", float(v)
        else:  # None (SQL NULL) is empty; anything else keeps its repr to be refused
            tokens[i] = "" if v is None else repr(v)
    return tokens, given


def _first(columns: list[_Column], test) -> tuple[int, _Column] | None:
    """The earliest row (and its column) whose text number passes ``test``, across columns."""
    hits = []
    for c in columns:
        mask = c.text & test(c)
        if mask.any():
            hits.append((int(np.argmax(mask)), c))
    return min(hits, key=lambda h: h[0]) if hits else None


def decide_culture(columns: list[_Column], labels: Sequence[str], where: str) -> str:
    """The one culture every text number of ``columns`` can have been written in."""
    bad = _first(columns, lambda c: ~c.readable("en-US") & ~c.readable("de-DE"))
    if bad:
        i, c = bad
        raise GazedriveError(
            f"{where}, {labels[i]}: column {c.name}: {c.tokens[i]!r} is not a number "
            f"({EXPECTED_FORMAT})"
        )
    misfit = {name: _first(columns, lambda c, n=name: ~c.readable(n)) for name in CULTURES}
    fitting = [name for name, hit in misfit.items() if hit is None]
    if len(fitting) == 1:
        return fitting[0]
    if fitting:  # both read every number: fine unless some number means different values
        both = _first(columns, lambda c: c.reads["en-US"] != c.reads["de-DE"])
        if both:
            i, c = both
            raise GazedriveError(
                f"{where}, {labels[i]}: column {c.name}: {c.tokens[i]!r} is "
                f"{c.reads['en-US'][i]:g} in en-US but {c.reads['de-DE'][i]:g} in de-DE, and "
                "no number in the file tells which culture exported it; expected at least "
                "one number with decimals (as OGAMA's N4 format writes them)"
            )
        return "en-US"
    # Neither fits: one number only de-DE can have written, another only en-US.
    order = {id(c): k for k, c in enumerate(columns)}  # same line: in column order
    seen = sorted(
        [(*misfit["en-US"], "de-DE (1.234,5)"), (*misfit["de-DE"], "en-US (1,234.5)")],
        key=lambda h: (h[0], order[id(h[1])]),
    )
    said = [f"{labels[i]}, column {c.name}: {c.tokens[i]!r} is {kind}" for i, c, kind in seen]
    raise GazedriveError(
        f"{where}: numbers in two cultures: {said[0]} but {said[1]}; expected one culture "
        "in the whole file"
    )


def _values(column: _Column, culture: str, labels: Sequence[str], where: str) -> np.ndarray:
    """Final values of a column (NaN where missing), each checked against its field."""
    field = FIELDS[column.name]
    values = np.where(column.text, column.reads[culture], column.given)
    values[column.missing] = np.nan
    with np.errstate(invalid="ignore"):
        outside = ~column.missing & ~((values >= field.low) & (values <= field.high))
        # NaN % 1 is NaN, not 0: missing values are masked out first
        fraction = ~column.missing & ~outside & (values % 1 != 0) & field.whole
    for bad, what in ((outside, "outside the valid range"), (fraction, "not a whole number")):
        if bad.any():
            i = int(np.argmax(bad))
            shown = column.tokens[i] or f"{column.given[i]:g}"
            raise GazedriveError(
                f"{where}, {labels[i]}: column {column.name}: {shown!r} is {what} "
                f"(expected {field.expected})"
            )
    return values


def parse_numbers(
    columns: dict[str, Sequence[Any]], labels: Sequence[str], where: str
) -> dict[str, np.ndarray]:
    """Parse numeric columns (names of :data:`FIELDS`) of one file or table together.

    Empty fields (and a NaN symbol where a field allows it) become NaN. Text numbers may
    carry group separators; their culture (en-US or de-DE) is decided from all the text
    numbers at once. Values stored as numbers (SQLite) are taken as they are. Anything
    unreadable, in two cultures, ambiguous, non-finite or out of range raises a
    GazedriveError naming ``where``, the line or row (``labels``) and the column.
    """
    parsed = [_column(name, values) for name, values in columns.items()]
    culture = decide_culture(parsed, labels, where)
    return {c.name: _values(c, culture, labels, where) for c in parsed}


def numbers(values: Sequence[Any], column: str, labels: Sequence[str], where: str) -> np.ndarray:
    """One numeric column on its own (a database column): see :func:`parse_numbers`."""
    return parse_numbers({column: values}, labels, where)[column]
