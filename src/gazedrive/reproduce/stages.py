"""A resumable sequence of named stages.

Each stage, once finished, writes a marker ``<out>/stages/<name>.json`` holding the hash of
the settings it ran with and how long it took. Re-running skips every stage whose marker
matches, so a killed ``reproduce`` continues at the first unfinished stage; a stage whose
settings changed runs again (and so does everything after it, whose inputs changed).

A running stage also keeps ``<name>.partial.json`` up to date (every few seconds) with the
time it has spent so far, so when a long stage is killed and resumed — a paper-scale run
spans several sittings — its recorded time is the sum over all attempts, not just the last
one (an upper bound: the work redone after a kill, e.g. a half-finished epoch, counts too).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from gazedrive.io import write_json

HEARTBEAT_SECONDS = 5.0  # how often a running stage records its time so far


@dataclass(frozen=True)
class Stage:
    name: str
    run: Callable[[], Any]
    settings: dict  # what the stage's outputs depend on, hashed into its marker


def settings_hash(settings: dict) -> str:
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode()).hexdigest()[
        :12
    ]


def run_stages(stages: list[Stage], out: Path, stream: TextIO | None = None) -> dict[str, dict]:
    """Run (or skip) each stage in order; return {name: {seconds, skipped}} per stage, with a
    skipped stage's seconds taken from the run that completed it. Progress lines go to
    ``stream``, by default the ``sys.stderr`` of the call (not of the import: a test's or a
    notebook's replaced stderr must see them)."""
    stream = sys.stderr if stream is None else stream
    markers = out / "stages"
    markers.mkdir(parents=True, exist_ok=True)
    timings: dict[str, dict] = {}
    upstream_ran = False
    width = len(str(len(stages)))
    for i, stage in enumerate(stages, 1):
        marker = markers / f"{stage.name.replace(' ', '_')}.json"
        digest = settings_hash(stage.settings)
        prefix = f"[{i:>{width}}/{len(stages)}] {stage.name:<24}"
        done = _read_marker(marker)
        if not upstream_ran and done.get("hash") == digest:
            timings[stage.name] = {"seconds": done.get("seconds", 0.0), "skipped": True}
            print(f"{prefix} skipped (complete, took {done.get('seconds', 0):.1f} s)", file=stream)
            continue
        partial = marker.with_suffix(".partial.json")
        earlier = _read_marker(partial)
        before = float(earlier.get("seconds", 0.0)) if earlier.get("hash") == digest else 0.0
        attempts = int(earlier.get("attempts", 0)) + 1 if before else 1
        resumed = f" (resuming: {before:.0f} s spent before)" if before else ""
        print(f"{prefix} running ...{resumed}", file=stream, flush=True)
        with _StopWatch(partial, digest, before, attempts) as watch:
            stage.run()
        seconds = watch.seconds()
        write_json(
            marker,
            {"hash": digest, "seconds": seconds, "attempts": attempts, "settings": stage.settings},
        )
        partial.unlink(missing_ok=True)
        timings[stage.name] = {"seconds": seconds, "skipped": False, "attempts": attempts}
        upstream_ran = True
        print(f"{prefix} done in {seconds:.1f} s", file=stream, flush=True)
    return timings


class _StopWatch:
    """Times a stage, adding the time of earlier killed attempts, and records the running
    total in ``partial`` every ``every`` seconds from a daemon thread."""

    def __init__(self, partial: Path, digest: str, before: float, attempts: int) -> None:
        self.partial, self.digest, self.before, self.attempts = partial, digest, before, attempts
        self.every = HEARTBEAT_SECONDS
        self.start = time.perf_counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)

    def seconds(self) -> float:
        return self.before + time.perf_counter() - self.start

    def _write(self) -> None:
        record = {"hash": self.digest, "seconds": self.seconds(), "attempts": self.attempts}
        write_json(self.partial, record)

    def _beat(self) -> None:
        while not self._stop.wait(self.every):
            with contextlib.suppress(OSError):  # a full disk must not kill the stage
                self._write()

    def __enter__(self) -> _StopWatch:
        self._write()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _read_marker(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
