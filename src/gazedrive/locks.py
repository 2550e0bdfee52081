"""One writer per folder: a lock file naming who writes there, taken by every writing verb.

Two processes writing one dataset, run or reproduction folder (a second terminal, a job
scheduler's retry, a notebook cell run again) would interleave their stages; the outcome
depends on timing. Every CLI verb that writes a folder holds :class:`FolderLock` on it while
it runs: a file ``.<folder name>.gazedrive-lock`` beside the folder (in its parent, so the
folder itself stays exactly what the verb writes, and a verb that refuses before any work
creates nothing) with the holder's PID, host, command and start time. A second writer is
refused in one line naming the holder: on the folder itself, on a folder above it
(``reproduce --out X`` writes ``X/data``) or on one inside it. A lock whose process is gone
(killed, the machine restarted) is taken over with a note. Readers (``info``, ``check``,
``view``) never look at locks, so they never wait.

Only the CLI takes locks; library calls inside one verb (``reproduce`` running collect,
training and evaluation in-process) run under that verb's lock.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

from gazedrive.errors import GazedriveError

SUFFIX = ".gazedrive-lock"


def lock_path(folder: Path) -> Path:
    """Where the lock of ``folder`` lives: beside it, in its parent."""
    return folder.parent / f".{folder.name}{SUFFIX}"


def _start_ticks(pid: int) -> str | None:
    """A process's start time in clock ticks since boot (Linux), to tell a live holder from
    a new process that was given the dead holder's PID."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]  # field 22, counted after the command name


def _alive(holder: dict[str, Any]) -> bool:
    pid = holder.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's live process
    ticks = holder.get("start_ticks")
    return ticks is None or _start_ticks(pid) in (None, ticks)


def _read(path: Path) -> dict[str, Any] | None:
    """The holder a lock file names, or None when there is none or it cannot be read (a
    torn write cannot happen: a lock appears whole, by link; a hand-edited one can)."""
    try:
        holder = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return holder if isinstance(holder, dict) else None


def describe(holder: dict[str, Any]) -> str:
    return (
        f"PID {holder.get('pid')} on {holder.get('host')} (`{holder.get('command')}`, "
        f"since {holder.get('started')})"
    )


class FolderLock:
    """``with FolderLock(folder):`` — hold the lock of ``folder`` while writing it.

    Where the folder does not exist yet, the lock is taken on its topmost missing ancestor
    (beside the nearest folder that exists), so nothing but the lock file is created, and a
    second writer of the same new path is refused all the same.
    """

    def __init__(self, folder: str | Path, command: str | None = None) -> None:
        self.folder = Path(folder).absolute()
        target = self.folder
        while target.parent != target and not target.parent.exists():
            target = target.parent
        self.target = target  # the folder the lock file names
        self.path = lock_path(target)
        self.command = command or " ".join(["gazedrive", *sys.argv[1:]])
        self.held = False

    def _holder(self) -> dict[str, Any]:
        pid = os.getpid()
        return {
            "pid": pid,
            "host": socket.gethostname(),
            "command": self.command,
            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
            "start_ticks": _start_ticks(pid),
        }

    def _refuse_if_held(self, path: Path, where: str) -> None:
        """Refuse when ``path`` names a live holder; a dead holder's lock is removed."""
        holder = _read(path)
        if holder is None:
            if path.exists():
                raise GazedriveError(
                    f"{path}: a lock file that cannot be read; if no gazedrive is writing "
                    f"{where}, delete it"
                )
            return
        if holder.get("host") != socket.gethostname():
            raise GazedriveError(
                f"{self.folder}: {where} is being written by {describe(holder)}; wait for it, "
                f"or, if that process is gone, delete {path}"
            )
        if _alive(holder):
            raise GazedriveError(
                f"{self.folder}: {where} is being written by {describe(holder)}; wait for it "
                "to finish or stop it (readers such as info, check and view need not wait)"
            )
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        print(
            f"gazedrive: {where}: took over the lock of {describe(holder)}, which is no longer "
            "running",
            file=sys.stderr,
        )

    def _check_others(self) -> None:
        for above in self.target.parents:
            if above.parent != above:
                self._refuse_if_held(lock_path(above), f"the folder above it, {above},")
        if self.target.is_dir():
            for inside in sorted(self.target.rglob(f".*{SUFFIX}")):
                folder = inside.parent / inside.name[1 : -len(SUFFIX)]
                self._refuse_if_held(inside, f"{folder}, inside it,")

    def acquire(self) -> FolderLock:
        if not self.target.parent.is_dir() or (self.folder.exists() and not self.folder.is_dir()):
            return self  # a file where a folder should be: the verb itself says so
        writable = self.folder if self.folder.exists() else self.target.parent
        if not os.access(writable, os.W_OK):
            raise GazedriveError(
                f"{writable}: read-only (this process may not write there); a writing verb "
                "needs a folder it may write: copy the data somewhere writable, or give an "
                "output folder elsewhere (readers such as info, check and view work on "
                "read-only data)"
            )
        self._check_others()
        temp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
        try:
            temp.write_text(json.dumps(self._holder()))
        except OSError as exc:
            raise GazedriveError(
                f"{self.target.parent}: cannot write the lock of {self.target.name} there "
                f"({exc.strerror or exc}); a writing verb needs a folder it may write"
            ) from exc
        try:
            # Linked into place whole: the link fails if another writer got there first, so
            # exactly one of two racing writers wins.
            for _attempt in range(2):
                try:
                    os.link(temp, self.path)
                    self.held = True
                    return self
                except FileExistsError:
                    self._refuse_if_held(self.path, "it")  # returns only for a dead holder
            raise GazedriveError(f"{self.path}: another writer took the lock at the same time")
        finally:
            temp.unlink(missing_ok=True)

    def release(self) -> None:
        if not self.held:
            return
        self.held = False
        holder = _read(self.path)
        if holder is not None and holder.get("pid") == os.getpid():
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
