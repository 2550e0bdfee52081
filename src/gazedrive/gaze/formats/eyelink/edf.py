"""Read an SR Research EyeLink EDF file (the tracker's own binary recording) into the same blocks as an ASC file gives.

Needs the optional eyelinkio package (``pip install 'gazedrive[eyelink]'``), whose wheel
ships SR Research's EDF access library; :mod:`.edf_worker` reads the file with it in a child
process (a damaged file can crash the library) and this module turns what it wrote into
:class:`~gazedrive.gaze.formats.eyelink.asc.Block` objects by the rules the ASC reader
follows, so an EDF and the ASC edf2asc makes of it import alike:

- each recording (RECORDING_INFO state 1 … state 0) is one block, numbered from 1 in file
  order, as edf2asc writes one ``START … END`` per recording;
- times stay on the tracker clock in ms (the ASC's numbers; seconds once a recording is
  made), a 2000 Hz sample flagged "+0.5 ms" half a ms later;
- the recorded eye(s) and the rate come from the recording's header (``SAMPLES GAZE ...
  RATE`` in ASC); samples must hold GAZE (screen pixel) positions, a missing value is NaN;
- messages are events by their text, with the ``<offset> <text>`` convention, TRIALID and
  GAZE_COORDS / DISPLAY_COORDS read as in ASC; button presses are ``BUTTON n`` events and
  input changes ``INPUT v``; messages outside a recording belong to the next one (after
  the last: to the last);
- blink ends give the intervals whose samples are invalid, for the eye that blinked.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.eyelink.asc import EYES, Block, screen_of, split_offset
from gazedrive.gaze.formats.screen import EDF_MAGIC, MAX_SCREEN_PX

WORKER = Path(__file__).with_name("edf_worker.py")
INSTALL = "pip install 'gazedrive[eyelink]'"
SAMPLE_GAZEXY = 0x0400  # RECORDING_INFO sflags: the samples hold gaze x, y
REC_EYES = {1: ("LEFT",), 2: ("RIGHT",), 3: EYES}  # RECORDING_INFO eye: 1 left, 2 right, 3 both
WORKER_FAILS = {
    3: f"reading EDF files needs eyelinkio: {INSTALL} (or convert it with edf2asc and "
    "import the .asc)",
    4: "eyelinkio's EDF library did not load",
}


def is_edf(path: str | Path) -> bool:
    """An EDF file by its suffix or its first bytes (ASC files are text)."""
    path = Path(path)
    if path.suffix.lower() == ".edf":
        return True
    try:
        with path.open("rb") as fh:
            return fh.read(len(EDF_MAGIC)) == EDF_MAGIC
    except OSError:
        return False


def have_eyelinkio() -> bool:
    return importlib.util.find_spec("eyelinkio") is not None


def read_blocks(path: str | Path) -> list[Block]:
    """Every recording of an EDF file as a block, in file order."""
    path = Path(path)
    if not path.is_file():
        raise GazedriveError(f"{path}: no such file")
    if not have_eyelinkio():
        raise GazedriveError(f"{path}: {WORKER_FAILS[3]}")
    with tempfile.TemporaryDirectory(prefix="gazedrive-edf-") as tmp:
        run = subprocess.run(
            [sys.executable, str(WORKER), str(path.resolve()), tmp],
            capture_output=True,
            text=True,
            errors="replace",
            check=False,
        )
        if run.returncode != 0:
            raise GazedriveError(f"{path}: {_failure(run)}")
        samples = np.load(Path(tmp) / "samples.npy", allow_pickle=False)
        items = json.loads((Path(tmp) / "items.json").read_text(encoding="utf-8"))
    return _blocks(items, samples, str(path))


def _failure(run: subprocess.CompletedProcess) -> str:
    if run.returncode in WORKER_FAILS:
        detail = run.stderr.strip().splitlines()[-1:] if run.returncode == 4 else []
        return WORKER_FAILS[run.returncode] + (f" ({detail[0]})" if detail else "")
    if run.returncode < 0:
        why = f"the EDF library crashed on it (signal {-run.returncode})"
    else:
        said = " ".join((run.stdout + " " + run.stderr).split())  # the library prints to stdout
        said = said.replace("loadEvents = 1", "").strip()
        why = f"the EDF library could not read it ({said[:200] or f'status {run.returncode}'})"
    return f"not a readable EyeLink EDF file: {why}; is it cut short or damaged?"


def _blocks(items: list[list], samples: np.ndarray, where: str) -> list[Block]:
    blocks: list[Block] = []
    block: Block | None = None
    pending: list[tuple[float, tuple[str, ...], str]] = []
    coords: dict[str, tuple[int, int]] = {}
    trial = ""

    def add(t_ms: float, text: str, k: int) -> None:
        (block.events if block is not None else pending).append(
            (t_ms / 1000.0, (text,), f"item {k}")
        )

    for k, item in enumerate(items, 1):
        kind = item[0]
        if kind == "start":
            _, t0, rate, eye, sflags = item
            label = f"{where} (block {len(blocks) + 1}, tracker time {t0} ms)"
            if block is not None:
                raise GazedriveError(f"{label}: begins while block {block.number} has not ended")
            if not sflags & SAMPLE_GAZEXY:
                raise GazedriveError(
                    f"{label}: the samples hold no GAZE screen positions (recorded without "
                    "gaze data); nothing to import"
                )
            if eye not in REC_EYES:
                raise GazedriveError(f"{label}: unknown eye code {eye} in the recording header")
            block = Block(
                len(blocks) + 1,
                k,
                eyes=REC_EYES[eye],
                rate=rate if 0 < rate <= 1e5 else None,
                events=pending,
                trial=trial,
                origin=f"tracker time {t0} ms",
            )
            pending, trial = [], ""
        elif kind == "end":
            if block is not None:
                block.screen = coords.get("GAZE_COORDS") or coords.get("DISPLAY_COORDS")
                blocks.append(block)
                block = None
        elif kind == "msg":
            _, t, text = item
            offset, body = split_offset(text.strip())
            words = body.split()
            if words and words[0] in ("GAZE_COORDS", "DISPLAY_COORDS"):
                try:
                    coords[words[0]] = screen_of(words)
                except ValueError as exc:
                    raise GazedriveError(f"{where}, message at {t} ms: {exc}") from None
            if words and words[0] == "TRIALID":
                if block is not None:
                    block.trial = " ".join(words[1:])
                else:
                    trial = " ".join(words[1:])
            add(t - offset, body, k)
        elif kind == "button":  # state in the low byte, which buttons changed in the high
            _, t, buttons = item
            for bit in range(8):
                if buttons >> 8 & 1 << bit and buttons & 1 << bit:
                    add(t, f"BUTTON {bit + 1}", k)
        elif kind == "input":
            add(item[1], f"INPUT {item[2]}", k)
        elif block is not None:  # the end of a blink, fixation or saccade
            name, eye, start, end = item
            block.counts[name] = block.counts.get(name, 0) + 1
            if name == "blink" and eye in (0, 1):
                block.blinks.append((EYES[eye], float(start), float(end)))
    if block is not None:  # the library ends an unfinished recording; be safe all the same
        raise GazedriveError(
            f"{where} (block {block.number}, {block.origin}): the recording has no end "
            "(is the file cut short?)"
        )
    if not blocks:
        raise GazedriveError(f"{where}: no recording in it (an EDF file of messages only?)")
    if pending:
        blocks[-1].events.extend(pending)
    for b in blocks:
        _fill(b, samples[samples[:, 0] == b.number], where)
    return blocks


def _fill(block: Block, rows: np.ndarray, where: str) -> None:
    """The block's sample times (ms) and x, y per recorded eye, checked as ASC samples are."""
    label = f"{where} (block {block.number}, {block.origin})"
    if not len(rows):
        raise GazedriveError(f"{label}: the recording holds no samples")
    t = rows[:, 1]
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):
        i = back[0]
        raise GazedriveError(
            f"{label}: time goes backwards ({t[i]:.10g} ms then {t[i + 1]:.10g} ms)"
        )
    columns = [c for eye in block.eyes for c in ((2, 3) if eye == "LEFT" else (4, 5))]
    points = rows[:, columns]
    far = np.flatnonzero((np.abs(points) > MAX_SCREEN_PX).any(1))
    if len(far):
        raise GazedriveError(
            f"{label}: the sample at {t[far[0]]:.10g} ms lies outside ±{MAX_SCREEN_PX} px"
        )
    block.t = t
    block.points = points
