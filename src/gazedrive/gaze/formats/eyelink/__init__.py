"""Read an SR Research EyeLink ASC file (EDF2ASC's text form of an EDF) or the EDF itself into recordings.

An EDF file (by its suffix or its ``SR_RESEARCH_`` first bytes) is read by :mod:`.edf`
(needs ``pip install 'gazedrive[eyelink]'``) into the same blocks, turned into recordings
here the same way.

Our own small reader rather than pymovements' (which would bring polars and more with it):
we need only the gaze samples, the messages and the block structure, and we want every
malformed line named with its number, as the OGAMA and Pro Lab readers do.

The layout, as SR Research's EyeLink manuals document it ("The ASC File Format"):

- ``**`` lines are the file preamble; blank lines and lines starting with ``#``, ``/`` or ``;``
  are comments.
- ``START <time> <eyes> <types>`` … ``END <time> <types> RES <xr> <yr>`` enclose one recording
  block; every sample and eye event lies inside one. One block is one episode.
- ``SAMPLES GAZE LEFT|RIGHT|LEFT RIGHT [VEL] [RES] RATE <hz> ...`` after ``START`` says what
  the sample lines hold; only GAZE (screen pixel) samples are usable here.
- Sample lines begin with the time in ms: ``<time> <xp> <yp> <ps>`` (monocular) or
  ``<time> <xpl> <ypl> <psl> <xpr> <ypr> <psr>`` (binocular), then velocity, resolution and
  status fields we ignore; a missing value is ``.``. At 2000 Hz two lines share a time; the
  second is 0.5 ms later.
- ``MSG <time> [<offset>] <text>``: a message; with an integer offset the event happened at
  ``time - offset``. Messages are the sync markers (by their whole text, e.g. ``start``);
  ``GAZE_COORDS`` / ``DISPLAY_COORDS <left> <top> <right> <bottom>`` give the screen size.
  ``BUTTON <time> <n> 1`` presses (text ``BUTTON n``) and ``INPUT <time> <v>`` (``INPUT v``)
  can be markers too.
- ``SFIX/EFIX``, ``SSACC/ESACC``, ``SBLINK/EBLINK <eye> <stime> [<etime> ...]``: eye events;
  samples of an eye within one of its blinks are invalid.

Times are EyeLink's unsigned 32-bit ms; positions must lie within ±100,000 px.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.eyelink.asc import Block, LineReader
from gazedrive.gaze.formats.eyelink.edf import is_edf, read_blocks
from gazedrive.gaze.formats.screen import (
    ScreenImportConfig,
    ScreenRecording,
    attach,
    hint,
    read_text,
)

SOURCE = "eyelink"


@dataclass(frozen=True)
class EyeLinkImportConfig(ScreenImportConfig):
    markers: dict = field(default_factory=lambda: {"start": "start", "end": "end"})
    # Binocular samples: the mean of the valid eyes, or "left" / "right".
    eye: str = field(default="mean", metadata={"choices": ("mean", "left", "right")})


def _recording(block: Block, config: EyeLinkImportConfig, where: str) -> ScreenRecording:
    label = f"{where} (block {block.number}, {block.origin or f'line {block.line}'})"
    if not len(block.t):
        raise GazedriveError(
            f"{label}: no samples; convert the EDF with samples (edf2asc without -e)"
        )
    t_ms = np.array(block.t, dtype=np.float64)
    rate = block.rate
    if rate and rate > 1000:  # two samples per ms time stamp: the second is 1/rate later
        same = np.flatnonzero(np.diff(t_ms) == 0) + 1
        t_ms[same] += 1000.0 / rate
    xy = np.array(block.points, dtype=np.float64).reshape(len(t_ms), len(block.eyes), 2)
    ok = np.isfinite(xy).all(2)
    for eye, start, end in block.blinks:
        if eye in block.eyes:
            ok[(t_ms >= start) & (t_ms <= end), block.eyes.index(eye)] = False
    if config.eye != "mean":
        eye = config.eye.upper()
        if eye not in block.eyes:
            raise GazedriveError(
                f"{label}: the block recorded {' '.join(block.eyes)} only; --eye {config.eye} is not there"
            )
        use = [block.eyes.index(eye)]
    else:
        use = list(range(len(block.eyes)))
    weights = ok[:, use].astype(np.float64)
    count = weights.sum(1)
    with np.errstate(invalid="ignore"):
        gaze = np.nansum(np.where(ok[:, use, None], xy[:, use], 0.0), 1) / count[:, None]
    valid = count > 0
    gaze[~valid] = np.nan
    return ScreenRecording(
        key=str(block.number),
        t=t_ms / 1000.0,
        gaze=gaze,
        valid=valid,
        events=block.events,
        where=label,
        screen_size=block.screen,
        rate_hz=rate,
        extra={
            "block": block.number,
            "trial": block.trial,
            "eyes": [e.lower() for e in block.eyes],
            "eye": config.eye,
            **{f"{k}s": v for k, v in sorted(block.counts.items())},
        },
    )


def read_asc(path: str | Path, config: EyeLinkImportConfig) -> list[ScreenRecording]:
    """Every START ... END block of an ASC file as a recording, in file order."""
    path = Path(path)
    text = read_text(path)
    reader = LineReader(str(path))
    for n, raw in enumerate(text.split("\n"), 1):
        line = raw.strip()
        if not line or line[0] in "#/;" or line.startswith("**"):
            continue
        reader.line(n, line)
    if reader.block is not None:
        raise GazedriveError(
            f"{path}, line {reader.block.line}: the block begun here has no END (is the file cut short?)"
        )
    if not reader.blocks:
        raise GazedriveError(
            f"{path}: no recording block (START ... END); not an EyeLink ASC file with "
            f"samples{hint(path, text, 'EyeLink')}"
        )
    if reader.pending:  # messages after the last block belong to it
        reader.blocks[-1].events.extend(reader.pending)
    return [_recording(b, config, str(path)) for b in reader.blocks]


def read_edf(path: str | Path, config: EyeLinkImportConfig) -> list[ScreenRecording]:
    """Every recording of an EDF file as a recording, in file order (needs eyelinkio)."""
    return [_recording(b, config, str(path)) for b in read_blocks(path)]


def read_eyelink(path: str | Path, config: EyeLinkImportConfig) -> list[ScreenRecording]:
    """An EDF file's recordings or an ASC file's blocks, by what the file is."""
    return read_edf(path, config) if is_edf(path) else read_asc(path, config)


def import_eyelink(
    path: str | Path, root: str | Path, config: EyeLinkImportConfig, overwrite: bool = False
) -> dict[int, Path]:
    """Import every mapped block as an episode's gaze stream; return episode → file."""
    return attach(read_eyelink(path, config), path, root, config, SOURCE, overwrite, what="block")
