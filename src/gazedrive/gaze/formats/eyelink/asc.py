"""The lines of an EyeLink ASC file, read one by one into its START ... END recording blocks.

The layout is described in gazedrive.gaze.formats.eyelink, which turns the blocks into recordings.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.screen import MAX_SCREEN_PX

MAX_TIME_MS = 2**32 - 1
EYES = ("LEFT", "RIGHT")
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)")
_INTEGER = re.compile(r"[+-]?[0-9]+")
# The line keywords SR Research documents for ASC files; any other line is refused, so a
# damaged sample line (its time replaced by a word) cannot pass as a line we may skip.
IGNORED = frozenset({"EVENTS", "PRESCALER", "VPRESCALER", "PUPIL"})
EYE_EVENTS = frozenset({"SFIX", "SSACC", "SBLINK", "EFIX", "ESACC", "EBLINK"})
KEYWORDS = IGNORED | EYE_EVENTS | {"START", "END", "SAMPLES", "MSG", "BUTTON", "INPUT"}


@dataclass
class Block:
    number: int
    line: int
    eyes: tuple[str, ...] = ()  # from the SAMPLES line; () until it is read
    rate: float | None = None
    t: list[float] = field(default_factory=list)
    points: list[tuple[float, ...]] = field(default_factory=list)  # x, y per sampled eye
    blinks: list[tuple[str, float, float]] = field(default_factory=list)
    events: list[tuple[float, tuple[str, ...], str]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    trial: str = ""
    screen: tuple[int, int] | None = None
    origin: str = ""  # where it begins, for messages: "line N" in an ASC file by default


def split_offset(body: str) -> tuple[float, str]:
    """A message's ``[<offset>] <text>``: the offset in ms (0 without one) and the text; the
    event happened ``offset`` ms before the message's time (Data Viewer's convention)."""
    first, _, rest = body.partition(" ")
    if _INTEGER.fullmatch(first) and rest.strip():
        return float(first), rest.strip()
    return 0.0, body


def screen_of(words: list[str]) -> tuple[int, int]:
    """The screen size a ``GAZE_COORDS`` / ``DISPLAY_COORDS <left> <top> <right> <bottom>``
    message gives; ValueError (the reason) when it gives none."""
    if len(words) < 5 or not all(_NUMBER.fullmatch(w) for w in words[1:5]):
        raise ValueError(f"{words[0]}: expected <left> <top> <right> <bottom> in pixels")
    left, top, right, bottom = (float(w) for w in words[1:5])
    size = (round(right - left + 1), round(bottom - top + 1))
    if not all(1 <= s <= MAX_SCREEN_PX for s in size):
        raise ValueError(f"{words[0]}: a screen of {size[0]} x {size[1]} px is not a screen")
    return size


class LineReader:
    """Line-by-line state: the open block, messages waiting for one, the screen size."""

    def __init__(self, where: str) -> None:
        self.where = where
        self.blocks: list[Block] = []
        self.block: Block | None = None
        self.pending: list[tuple[float, tuple[str, ...], str]] = []
        self.coords: dict[str, tuple[int, int]] = {}
        self.trial = ""  # TRIALID text waiting for the next block

    def fail(self, n: int, what: str) -> GazedriveError:
        return GazedriveError(f"{self.where}, line {n}: {what}")

    def number(self, token: str, n: int, what: str, missing_ok: bool = False) -> float:
        if missing_ok and token == ".":
            return float("nan")
        if not _NUMBER.fullmatch(token):
            raise self.fail(n, f"{what} {token!r} is not a number")
        return float(token)

    def time(self, tokens: list[str], i: int, n: int, what: str = "time") -> float:
        if len(tokens) <= i:
            raise self.fail(n, f"{tokens[0]} line without a {what}")
        value = self.number(tokens[i], n, what)
        if not 0 <= value <= MAX_TIME_MS:
            raise self.fail(n, f"{what} {tokens[i]} is outside 0..{MAX_TIME_MS} ms")
        return value

    def inside(self, n: int, keyword: str) -> Block:
        if self.block is None:
            raise self.fail(n, f"{keyword} outside a START ... END recording block")
        return self.block

    def line(self, n: int, text: str) -> None:
        tokens = text.split()
        head = tokens[0]
        if _NUMBER.fullmatch(head):
            self.sample(n, tokens)
        elif head not in KEYWORDS:
            raise self.fail(
                n,
                f"{head[:20]!r} is neither a sample time nor an EyeLink keyword "
                "(MSG, START, END, SAMPLES, SFIX, EFIX, ...)",
            )
        elif head == "START":
            if self.block is not None:
                raise self.fail(
                    n, f"START while the block begun on line {self.block.line} has no END"
                )
            self.time(tokens, 1, n)
            self.block = Block(len(self.blocks) + 1, n, events=self.pending, trial=self.trial)
            self.pending, self.trial = [], ""
        elif head == "END":
            block = self.inside(n, "END")
            self.time(tokens, 1, n)
            block.screen = self.coords.get("GAZE_COORDS") or self.coords.get("DISPLAY_COORDS")
            self.blocks.append(block)
            self.block = None
        elif head == "SAMPLES":
            self.samples_line(n, tokens)
        elif head == "MSG":
            self.message(n, text, tokens)
        elif head in ("BUTTON", "INPUT"):
            t = self.time(tokens, 1, n)
            values = tokens[2:4] if head == "BUTTON" else tokens[2:3]
            if len(values) < (2 if head == "BUTTON" else 1) or not all(
                _INTEGER.fullmatch(v) for v in values
            ):
                raise self.fail(n, f"{head} line: expected whole numbers after the time")
            if head == "INPUT" or values[1] == "1":
                self.add_event((t / 1000.0, (f"{head} {values[0]}",), f"line {n}"))
        elif head in EYE_EVENTS:
            self.eye_event(n, head, tokens)
        # IGNORED keywords (EVENTS, PRESCALER, PUPIL, ...) describe data we do not use.

    def add_event(self, event: tuple[float, tuple[str, ...], str]) -> None:
        (self.block.events if self.block is not None else self.pending).append(event)

    def samples_line(self, n: int, tokens: list[str]) -> None:
        block = self.inside(n, "SAMPLES")
        if len(tokens) < 2 or tokens[1] != "GAZE":
            kind = tokens[1] if len(tokens) > 1 else "nothing"
            raise self.fail(
                n, f"samples hold {kind}, not GAZE screen positions; convert with edf2asc -sg"
            )
        eyes = tuple(e for e in EYES if e in tokens[2:])
        if not eyes:
            raise self.fail(n, "SAMPLES line names no eye (expected LEFT, RIGHT or both)")
        if block.t:
            raise self.fail(n, "a second SAMPLES line after the block's samples began")
        block.eyes = eyes
        if "RATE" in tokens:
            i = tokens.index("RATE") + 1
            rate = self.number(tokens[i] if i < len(tokens) else "", n, "RATE")
            if not 0 < rate <= 1e5:
                raise self.fail(n, f"RATE {tokens[i]} is outside (0, 100000] Hz")
            block.rate = rate

    def sample(self, n: int, tokens: list[str]) -> None:
        block = self.inside(n, "sample")
        if not block.eyes:
            raise self.fail(n, "sample before the block's SAMPLES GAZE line")
        t = self.time(tokens, 0, n)
        need = 1 + 3 * len(block.eyes)
        if len(tokens) < need:
            raise self.fail(
                n,
                f"{len(tokens)} fields, expected at least {need} for SAMPLES {' '.join(block.eyes)}",
            )
        point = []
        for k, eye in enumerate(block.eyes):
            for j, axis in enumerate(("x", "y", "pupil")):
                value = self.number(
                    tokens[1 + 3 * k + j], n, f"{eye.lower()} {axis}", missing_ok=True
                )
                if axis != "pupil":
                    if abs(value) > MAX_SCREEN_PX:
                        raise self.fail(
                            n, f"{eye.lower()} {axis} {value:g} is outside ±{MAX_SCREEN_PX} px"
                        )
                    point.append(value)
        if block.t and t < block.t[-1]:
            raise self.fail(n, f"time goes backwards ({block.t[-1]:.10g} ms then {t:.10g} ms)")
        block.t.append(t)
        block.points.append(tuple(point))

    def message(self, n: int, text: str, tokens: list[str]) -> None:
        t = self.time(tokens, 1, n)
        parts = text.split(None, 2)
        body = parts[2].strip() if len(parts) > 2 else ""
        offset, body = split_offset(body)  # MSG <time> [<offset>] <text>
        t -= offset
        words = body.split()
        if words and words[0] in ("GAZE_COORDS", "DISPLAY_COORDS"):
            self.coords[words[0]] = self.screen(n, words)
        if words and words[0] == "TRIALID":  # sent just before START, usually
            if self.block is not None:
                self.block.trial = " ".join(words[1:])
            else:
                self.trial = " ".join(words[1:])
        self.add_event((t / 1000.0, (body,), f"line {n}"))

    def screen(self, n: int, words: list[str]) -> tuple[int, int]:
        try:
            return screen_of(words)
        except ValueError as exc:
            raise self.fail(n, str(exc)) from None

    def eye_event(self, n: int, head: str, tokens: list[str]) -> None:
        block = self.inside(n, head)
        if len(tokens) < 2 or tokens[1] not in ("L", "R"):
            raise self.fail(n, f"{head}: expected the eye (L or R) after the keyword")
        start = self.time(tokens, 2, n, "start time")
        if head.startswith("E"):
            end = self.time(tokens, 3, n, "end time")
            if end < start:
                raise self.fail(
                    n, f"{head}: ends ({end:.10g} ms) before it starts ({start:.10g} ms)"
                )
            block.counts[head[1:].lower()] = block.counts.get(head[1:].lower(), 0) + 1
            if head == "EBLINK":
                block.blinks.append(("LEFT" if tokens[1] == "L" else "RIGHT", start, end))
