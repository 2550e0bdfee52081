"""What every screen-pixel gaze file import shares: recordings → checked streams → episodes.

A vendor export (Tobii Pro Lab TSV, EyeLink ASC) is parsed by its own module into
:class:`ScreenRecording` objects: samples on the tracker's clock with the gaze point in
*screen* pixels, and the events the tracker logged (key presses, messages). This module then
does what the OGAMA import does with its trials, so every file format behaves alike:

- screen pixels → frame pixels through the rectangle the frame occupied on the screen
  (:func:`to_frame`, which the OGAMA import uses too). Without ``--frame-rect`` the rectangle
  is where gazedrive's own full-screen player puts the frame (:func:`gazedrive.gaze.live.tobii.
  fit_rect`: the largest whole-number scale, centred) on the screen size the file records;
- events whose text is a configured marker (``start=F5``) become the stream's sync markers;
- one recording becomes one episode (``--map KEY=EPISODE``, else in order; two recordings
  never share an episode), and every recording is turned into a checked stream before any
  file is written.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from gazedrive import constants
from gazedrive.config import StageConfig
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import GazeStream, refuse_existing, refuse_mixed_sources, write_stream

SQLITE_MAGIC = b"SQLite format 3\x00"  # the first 16 bytes of an SQLite file (OGAMA projects)
EDF_MAGIC = b"SR_RESEARCH_"  # how an EyeLink EDF file begins
MAX_SCREEN_PX = 100_000  # no screen is wider; also bounds gaze positions (as OGAMA's MAX_PX)


def check_frame_rect(frame_rect: tuple) -> tuple:
    """LEFT, TOP, WIDTH, HEIGHT in screen pixels: finite, on a screen of at most
    MAX_SCREEN_PX, the frame at least one pixel wide and high (ValueError otherwise)."""
    rect = tuple(float(v) for v in frame_rect)
    ok = (
        len(rect) == 4
        and all(math.isfinite(v) and abs(v) <= MAX_SCREEN_PX for v in rect)
        and min(rect[2:]) >= 1
    )
    if not ok:
        raise ValueError(
            f"frame_rect must be LEFT,TOP,WIDTH,HEIGHT in screen pixels with WIDTH, HEIGHT "
            f"in [1, {MAX_SCREEN_PX}] and |LEFT|, |TOP| ≤ {MAX_SCREEN_PX}, got {rect}"
        )
    return rect


def fit_rect(
    frame_size: tuple[int, int], screen_size: tuple[int, int]
) -> tuple[int, int, int, int]:
    """Largest whole-number scale of the frame centred on the screen: left, top, w, h px."""
    fw, fh = frame_size
    sw, sh = screen_size
    scale = max(1, min(sw // fw, sh // fh))
    w, h = fw * scale, fh * scale
    return (sw - w) // 2, (sh - h) // 2, w, h


@dataclass
class ScreenRecording:
    """One recording as a tracker file holds it: seconds on its clock, screen pixels."""

    key: str  # what --map names it by: Pro Lab's recording name, EyeLink's block number
    t: np.ndarray  # (N,) float64 seconds, non-decreasing
    gaze: np.ndarray  # (N, 2) screen pixels, NaN where the file has no point
    valid: np.ndarray  # (N,) bool: the tracker's own validity (eyes found, no blink)
    events: list[tuple[float, tuple[str, ...], str]]  # (seconds, texts it matches, "line N")
    where: str  # file (and recording), for messages
    screen_size: tuple[int, int] | None = None  # (width, height) px, if the file says
    rate_hz: float | None = None  # the file's stated rate, else estimated from t
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ScreenImportConfig(StageConfig):
    """Options every screen-pixel import shares; each format adds its own (subclasses)."""

    MARKER_FLAG: ClassVar[str] = "--marker"  # the CLI option that sets ``markers``

    frame_rect: tuple | None = None  # left, top, width, height in screen px; None: fit_rect
    markers: dict = field(default_factory=lambda: {"start": "F5", "end": "F6"})
    episode_map: dict = field(default_factory=dict)  # recording key → episode; {} = in order

    def __post_init__(self) -> None:
        if self.frame_rect is not None:
            object.__setattr__(self, "frame_rect", check_frame_rect(self.frame_rect))
        if not self.markers:
            raise ValueError("markers must name at least one marker, e.g. start=F5")
        object.__setattr__(self, "markers", {str(k): str(v) for k, v in self.markers.items()})
        episode_map = {str(k): int(v) for k, v in self.episode_map.items()}
        if len(episode_map) != len(self.episode_map):  # 1 and "1": one key, two episodes
            raise ValueError(f"episode_map names a recording twice: {self.episode_map}")
        if any(v < 0 for v in episode_map.values()):
            raise ValueError(f"episode numbers must be >= 0, got {episode_map}")
        object.__setattr__(self, "episode_map", episode_map)


def to_frame(
    points: np.ndarray, frame_rect: tuple[float, ...], frame_size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Screen pixels (N, 2) → frame pixels x, y, through the frame's rectangle on screen."""
    left, top, width, height = frame_rect
    fw, fh = frame_size
    return (points[:, 0] - left) * fw / width, (points[:, 1] - top) * fh / height


def frame_rect_for(
    rec: ScreenRecording, config: ScreenImportConfig, frame_size: tuple[int, int]
) -> tuple[float, ...]:
    """The configured rectangle, or where gazedrive's player shows the frame on this screen."""
    if config.frame_rect is not None:
        return config.frame_rect
    if rec.screen_size is None:
        raise GazedriveError(
            f"{rec.where}: the file does not say the screen size, so where the frame was "
            "shown is unknown; pass --frame-rect LEFT,TOP,WIDTH,HEIGHT"
        )
    return tuple(float(v) for v in fit_rect(frame_size, rec.screen_size))


def rate_of(t: np.ndarray) -> float:
    """Samples per second from the median interval (60 when that says nothing)."""
    dt = np.diff(t)
    median = float(np.median(dt)) if len(dt) else 0.0
    return 1.0 / median if median > 0 and 1.0 / median <= 1e5 else 60.0


def markers_of(
    rec: ScreenRecording, markers: dict[str, str], flag: str = "--marker"
) -> dict[str, float]:
    """The first event matching each marker's text (case and outer spaces ignored); ``flag``
    is the importer's option that names the markers, for the message when none is found."""
    found = {}
    for name, text in markers.items():
        want = text.strip().lower()
        for time, texts, _label in rec.events:
            if any(t.strip().lower() == want for t in texts):
                found[name] = time
                break
    if not found:
        wanted = ", ".join(f"{text!r} ({name})" for name, text in markers.items())
        seen = list(dict.fromkeys(t[1][0] for t in rec.events if t[1]))
        shown = ", ".join(repr(s if s.isprintable() else repr(s)[1:-1]) for s in seen[:6])
        raise GazedriveError(
            f"{rec.where}: no event {wanted}, so the stream cannot be synchronised "
            f"(events: {shown or 'none'}{', ...' if len(seen) > 6 else ''}); "
            f"name the events that mark the drive with {flag} NAME=TEXT"
        )
    return found


def to_stream(
    rec: ScreenRecording, config: ScreenImportConfig, frame_size: tuple[int, int], source: str
) -> GazeStream:
    """Screen → frame pixels, events → sync markers; a checked stream."""
    rect = frame_rect_for(rec, config, frame_size)
    x, y = to_frame(rec.gaze, rect, frame_size)
    stream = GazeStream(
        t=rec.t,
        x=x,
        y=y,
        valid=rec.valid & np.isfinite(x) & np.isfinite(y),
        source=source,
        rate_hz=rec.rate_hz if rec.rate_hz else rate_of(rec.t),
        markers=markers_of(rec, config.markers, config.MARKER_FLAG),
        extra={
            **rec.extra,
            "recording": rec.key,
            "file": rec.where,
            "frame_rect_on_screen": list(rect),
            "config": config.to_dict(),
        },
    )
    stream.check(rec.where)
    return stream


def by_key(recordings: list, key: Callable[[Any], Any], path: Path, what: str) -> dict:
    """Recordings by their --map key, refusing two under one key (the dict would keep one)."""
    found: dict = {}
    for rec in recordings:
        k = key(rec)
        if k in found:
            raise GazedriveError(f"{path}: two {what}s are both {k!r}; expected unique {what}s")
        found[k] = rec
    return found


def plan_episodes(
    keys: list,
    episodes: list[int],
    episode_map: dict | None,
    path: Path,
    root: Path,
    what: str = "recording",
) -> dict:
    """Recording (or OGAMA trial) key → episode: the configured map, else in order. Two
    recordings never share an episode: the second stream would replace the first."""
    if episode_map:
        unknown = [k for k in episode_map if k not in keys]
        if unknown:
            raise GazedriveError(
                f"{path}: no {what}(s) {', '.join(map(repr, unknown))} to map "
                f"({what}s: {', '.join(map(repr, keys))})"
            )
        plan = dict(episode_map)
    else:
        if len(keys) > len(episodes):
            raise GazedriveError(
                f"{path}: {len(keys)} {what}s but {root} has {len(episodes)} episodes; "
                f"say which {what} is which episode with --map {what.upper()}=EPISODE"
            )
        plan = dict(zip(keys, episodes, strict=False))
    first: dict[int, Any] = {}
    for key, episode in plan.items():
        if episode not in first:
            first[episode] = key
        elif episode_map:
            raise GazedriveError(
                f"{path}: --map: {what}s {first[episode]!r} and {key!r} both map to episode "
                f"{episode}; expected one {what} per episode"
            )
        else:  # in order onto a list of episodes that names one twice: a damaged index
            raise GazedriveError(
                f"{root}: episode {episode} is listed twice in {constants.META_DIR}/{constants.EPISODES_FILE}; "
                "expected each episode once"
            )
    missing = sorted(set(plan.values()) - set(episodes))
    if missing:
        raise GazedriveError(
            f"{root}: no episode(s) {', '.join(map(str, missing))} to attach gaze to"
        )
    return plan


def attach(
    recordings: list[ScreenRecording],
    path: str | Path,
    root: str | Path,
    config: ScreenImportConfig,
    source: str,
    overwrite: bool = False,
    what: str = "recording",
) -> dict[int, Path]:
    """Write one episode's stream per mapped recording; nothing is written if any fails.
    ``what`` is what the format calls a recording in messages (EyeLink: block)."""
    path, root = Path(path), Path(root)
    reader = DatasetReader(root)
    height, width = reader.dataset_info.height, reader.dataset_info.width
    found = by_key(recordings, lambda r: r.key, path, what)
    episodes = reader.episode_indices()
    plan = plan_episodes(list(found), episodes, config.episode_map, path, root, what)
    streams = {
        ep: to_stream(found[key], config, (width, height), source) for key, ep in plan.items()
    }
    refuse_existing(root, list(streams), overwrite)
    refuse_mixed_sources(root, list(streams), config)
    written = {ep: write_stream(root, ep, s) for ep, s in streams.items()}
    config.save(root / constants.GAZE_DIR / "config.json")
    return written


def read_text(path: str | Path) -> str:
    """A text export as str: UTF-8 (BOM or not) or UTF-16 with its BOM, else cp1252."""
    path = Path(path)
    if not path.is_file():
        raise GazedriveError(f"{path}: no such file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise GazedriveError(f"{path}: cannot read it ({exc.strerror or exc})") from exc
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        try:
            return data.decode("utf-16")
        except UnicodeDecodeError as exc:
            raise GazedriveError(f"{path}: starts with a UTF-16 mark but is not UTF-16") from exc
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("cp1252", errors="replace")  # both vendors' software runs on Windows


def looks_like(path: str | Path, text: str | None = None) -> str:
    """A guess at a gaze file's format from its content: for hints in error messages."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head16 = fh.read(16)
            if head16 == SQLITE_MAGIC:
                return "an OGAMA project database (gazedrive gaze import-ogama)"
            if head16.startswith(EDF_MAGIC):
                return "an EyeLink EDF file (gazedrive gaze import-eyelink)"
        head = (text if text is not None else read_text(path))[:4000]
    except (OSError, GazedriveError):
        return ""
    first = next((line for line in head.splitlines() if line.strip()), "")
    if "recording timestamp" in first.lower() and "\t" in first:
        return "a Tobii Pro Lab export (gazedrive gaze import-prolab)"
    if "SubjectName" in head and "GazePosX" in head:
        return "an OGAMA text export (gazedrive gaze import-ogama)"
    if "** CONVERTED FROM" in head or any(
        line.split()[:1] in (["START"], ["MSG"], ["SAMPLES"]) for line in head.splitlines()
    ):
        return "an EyeLink ASC file (gazedrive gaze import-eyelink)"
    return ""


def hint(path: str | Path, text: str | None, expected: str) -> str:
    """'; it looks like X' when the content suggests another importer, else ''."""
    guess = looks_like(path, text)
    return f"; it looks like {guess}" if guess and expected not in guess else ""


def one_line(name: str) -> str:
    """A name from the file as messages show it: as is, or escaped if it would break a line."""
    return name if name.isprintable() else repr(name)[1:-1]


def names_text(names: list[str]) -> str:
    # An empty name ('' from a blank cell) shown as '', not as nothing between two commas.
    return ", ".join(one_line(n) if n else "''" for n in names) or "none"


def choose_subject(
    subject: str, subjects: list[str], where: str, what: str = "subject", flag: str = "--subject"
) -> str:
    """The subject asked for (any case), else the only one; ``what`` and ``flag`` name them as
    the importer's option does (Pro Lab: participant, --participant)."""
    if not subjects:
        raise GazedriveError(f"{where}: no {what}s in it, so nothing to import")
    if subject:
        match = [s for s in subjects if s.lower() == subject.lower()]
        if not match:
            raise GazedriveError(
                f"{where}: no {what} {subject!r} ({what}s: {names_text(subjects)})"
            )
        return match[0]
    if len(set(subjects)) != 1:
        raise GazedriveError(
            f"{where}: {len(set(subjects))} {what}s ({names_text(subjects)}); "
            f"choose one with {flag}"
        )
    return subjects[0]
