"""A resumable sequence of named stages.

Each stage, once finished, writes a marker ``<out>/stages/<name>.json`` holding the hash of
the settings it ran with and how long it took. Re-running skips every stage whose marker
matches, so a killed ``reproduce`` continues at the first unfinished stage; a stage whose
settings changed runs again (and so does everything after it, whose inputs changed).
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from gazedrive.io import write_json


@dataclass(frozen=True)
class Stage:
    name: str
    run: Callable[[], Any]
    settings: dict  # what the stage's outputs depend on, hashed into its marker


def settings_hash(settings: dict) -> str:
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode()).hexdigest()[
        :12
    ]


def run_stages(stages: list[Stage], out: Path, stream: TextIO = sys.stderr) -> dict[str, dict]:
    """Run (or skip) each stage in order; return {name: {seconds, skipped}} per stage, with a
    skipped stage's seconds taken from the run that completed it."""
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
        print(f"{prefix} running ...", file=stream, flush=True)
        start = time.perf_counter()
        stage.run()
        seconds = time.perf_counter() - start
        write_json(marker, {"hash": digest, "seconds": seconds, "settings": stage.settings})
        timings[stage.name] = {"seconds": seconds, "skipped": False}
        upstream_ran = True
        print(f"{prefix} done in {seconds:.1f} s", file=stream, flush=True)
    return timings


def _read_marker(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
