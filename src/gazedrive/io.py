"""Crash-safe writes: write to a temporary file beside the target, then rename over it.

A rename within one directory is atomic on POSIX, so a reader sees the old file or the new
one, never half of one, and a crash mid-write leaves only a ``.tmp-*`` file behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from gazedrive.errors import GazedriveError

TMP_PREFIX = ".tmp-"
# The temporary files this process is writing now: what a process told to end at once
# (a pool worker's SIGTERM, gazedrive.parallel) removes before it exits.
_PENDING: set[Path] = set()


def remove_pending_temporaries() -> None:
    """Delete every temporary file an unfinished :func:`atomic_path` of this process holds."""
    for path in list(_PENDING):
        with contextlib.suppress(OSError):
            path.unlink()


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it to ``target`` on success."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX, suffix=target.suffix, dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    _PENDING.add(tmp_path)
    try:
        yield tmp_path
        # mkstemp creates files readable by their owner only; give the result the permissions
        # an ordinary open() would have (0666 less the umask).
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
        _PENDING.discard(tmp_path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(target: str | os.PathLike[str], write: Callable[[Path], None]) -> None:
    """Call ``write(tmp_path)`` and move the result to ``target`` only if it succeeded."""
    with atomic_path(target) as tmp:
        write(tmp)


def write_json(target: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as indented, key-sorted JSON, atomically."""
    text = json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n"
    atomic_write(target, lambda p: p.write_text(text))


def _json_default(value: Any) -> Any:
    # numpy scalars and paths turn up in configs; store them as plain JSON values.
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot store {type(value).__name__} in JSON")


def remove_stale_temporaries(folder: str | os.PathLike[str]) -> int:
    """Delete ``.tmp-*`` leftovers of writes that a crash interrupted; return how many."""
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    stale = [p for p in folder.rglob(f"{TMP_PREFIX}*") if p.is_file()]
    for p in stale:
        p.unlink()
    return len(stale)


def read_json(path: str | os.PathLike[str], what: str = "JSON file") -> dict[str, Any]:
    """Read a JSON object, or raise a one-line GazedriveError naming the file and ``what``
    was expected (missing, unreadable, not UTF-8, not JSON, or not an object)."""
    path = Path(path)
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise GazedriveError(f"{path}: missing (expected {what})") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise GazedriveError(f"{path}: cannot read {what} ({exc})") from exc
    except json.JSONDecodeError as exc:
        raise GazedriveError(f"{path}: invalid JSON in {what} ({exc})") from exc
    if not isinstance(value, dict):
        raise GazedriveError(f"{path}: {what} must be a JSON object, got {type(value).__name__}")
    return value
