"""The child process that opens an EDF file with SR Research's EDF access library and writes
out what gazedrive.gaze.formats.eyelink.edf needs, so that a damaged file which crashes the
library ends that child, not the import.

Run as ``python edf_worker.py FILE.edf OUTDIR`` (by path: it imports nothing of gazedrive, so
the child cannot pick up another installed copy). It uses the ctypes bindings to the library
that eyelinkio ships (``eyelinkio.edf._edf2py``: ``edf_open_file``, ``edf_get_next_data``,
``edf_get_float_data``, ``edf_close_file``, the functions of SR Research's EDF Access API),
not ``eyelinkio.read_edf``: that one puts all recordings on one clock of sample index / rate,
losing the tracker's times and where each recording begins and ends.

OUTDIR receives ``samples.npy`` (float64 rows: recording number from 1, time in ms, left x,
left y, right x, right y; NaN where the library marks a value missing) and ``items.json``
(every other item in file order: recording starts and ends, messages, buttons, inputs, the
ends of blinks, fixations and saccades). Exit status 0, or 3 without eyelinkio, 4 when its
library does not load, 5 when the library refuses the file (its reason on stderr).
"""

from __future__ import annotations

import ctypes
import json
import os
import sys
from pathlib import Path

import numpy as np

# Item types and flags as SR Research's edf.h numbers them (EDF Access API manual).
NO_PENDING_ITEMS = 0
ENDBLINK, ENDSACC, ENDFIX = 4, 6, 8
MESSAGEEVENT, BUTTONEVENT, INPUTEVENT = 24, 25, 28
RECORDING_INFO = 30
SAMPLE_TYPE = 200
SAMPLE_ADD_OFFSET = 0x0002  # the sample is 0.5 ms after its whole-ms time (2000 Hz)
MISSING = 1e8 - 1  # the library's float samples hold 1e8 where a value is missing
ENDS = {ENDBLINK: "blink", ENDSACC: "sacc", ENDFIX: "fix"}


def _text(raw: bytes) -> str:
    raw = raw.split(b"\x00", 1)[0]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("cp1252", errors="replace")


def read(source: str, out: Path) -> int:
    try:
        from eyelinkio.edf import _edf2py as api
    except ImportError as exc:
        print(f"eyelinkio is not installed ({exc})", file=sys.stderr)
        return 3
    except OSError as exc:  # the bundled libedfapi did not load
        print(f"EyeLink's EDF library did not load ({exc})", file=sys.stderr)
        return 4
    error = ctypes.c_int(0)
    # consistency check 2 (fix what it can), load events, load samples
    handle = api.edf_open_file(os.fsencode(source), 2, 1, 1, ctypes.byref(error))
    if not handle or error.value != 0:
        print(f"the EDF library refused it (error {error.value})", file=sys.stderr)
        return 5
    text_at = api.LSTRING.c.offset
    rows: list[tuple[float, ...]] = []
    items: list[list] = []
    recording = 0
    try:
        while True:
            kind = api.edf_get_next_data(handle)
            if kind == NO_PENDING_ITEMS:
                break
            data = api.edf_get_float_data(handle).contents
            if kind == SAMPLE_TYPE:
                s = data.fs
                t = s.time + (0.5 if s.flags & SAMPLE_ADD_OFFSET else 0.0)
                rows.append((recording, t, s.gx[0], s.gy[0], s.gx[1], s.gy[1]))
            elif kind == RECORDING_INFO:
                rec = data.rec
                if rec.state:
                    recording += 1
                    items.append(["start", rec.time, float(rec.sample_rate), rec.eye, rec.sflags])
                else:
                    items.append(["end", rec.time])
            elif kind == MESSAGEEVENT:
                e = data.fe
                text = ""
                if e.message:
                    lstring = e.message.contents
                    text = _text(ctypes.string_at(ctypes.addressof(lstring) + text_at, lstring.len))
                items.append(["msg", e.sttime, text])
            elif kind == BUTTONEVENT:
                items.append(["button", data.fe.sttime, data.fe.buttons])
            elif kind == INPUTEVENT:
                items.append(["input", data.fe.sttime, data.fe.input])
            elif kind in ENDS:
                e = data.fe
                items.append([ENDS[kind], e.eye, e.sttime, e.entime])
            # Other items (event starts, parser state, lost-data marks) carry nothing we use.
    finally:
        api.edf_close_file(handle)
    samples = np.array(rows, dtype=np.float64).reshape(len(rows), 6)
    samples[:, 2:][samples[:, 2:] >= MISSING] = np.nan
    np.save(out / "samples.npy", samples, allow_pickle=False)
    (out / "items.json").write_text(json.dumps(items), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(read(sys.argv[1], Path(sys.argv[2])))
