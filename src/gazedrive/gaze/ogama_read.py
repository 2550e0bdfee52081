"""Read OGAMA recordings: a text export or a project database (SQLite) → raw trials.

What the formats hold and how they are checked is in :mod:`gazedrive.gaze.ogama`. This module
tells the two apart by the file's first bytes and hands it to its reader
(:mod:`gazedrive.gaze.ogama_text` or :mod:`gazedrive.gaze.ogama_db`).
"""

from __future__ import annotations

from pathlib import Path

from gazedrive.errors import GazedriveError
from gazedrive.gaze.ogama_db import read_database
from gazedrive.gaze.ogama_recording import OgamaRecording, choose_subject
from gazedrive.gaze.ogama_text import read_text

SQLITE_MAGIC = b"SQLite format 3\x00"


def read_recordings(path: str | Path, subject: str = "") -> tuple[list[OgamaRecording], str]:
    """Recordings of one subject from a text export or a database; and the stream source."""
    path = Path(path)
    if not path.is_file():
        raise GazedriveError(f"{path}: no such file")
    with path.open("rb") as fh:
        is_db = fh.read(16) == SQLITE_MAGIC
    if is_db:
        return read_database(path, subject), "ogama-db"
    recordings = read_text(path)
    chosen = choose_subject(subject, sorted({r.subject for r in recordings}), str(path))
    return [r for r in recordings if r.subject == chosen], "ogama-text"
