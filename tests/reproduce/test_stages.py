"""Resumable stages: markers, skipping, and stage times that survive a kill."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from gazedrive.reproduce.stages import Stage, run_stages

SLOW_STAGE = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    import gazedrive.reproduce.stages as stages
    stages.HEARTBEAT_SECONDS = 0.1
    stages.run_stages([stages.Stage("slow", lambda: time.sleep(60), {"n": 1})], Path(sys.argv[1]))
    """
)


def test_finished_stages_are_skipped_and_changed_settings_rerun(tmp_path):
    ran: list[str] = []
    stages = [Stage(n, lambda n=n: ran.append(n), {"v": 1}) for n in ("a", "b")]
    run_stages(stages, tmp_path, stream=io.StringIO())
    again = run_stages(stages, tmp_path, stream=io.StringIO())
    assert ran == ["a", "b"] and all(t["skipped"] for t in again.values())
    changed = [Stage("a", lambda: ran.append("a"), {"v": 2}), stages[1]]
    run_stages(changed, tmp_path, stream=io.StringIO())
    assert ran == ["a", "b", "a", "b"]  # b's input changed with a
    marker = json.loads((tmp_path / "stages" / "a.json").read_text())
    assert marker["settings"] == {"v": 2} and marker["attempts"] == 1
    assert not list((tmp_path / "stages").glob("*.partial.json"))


def test_a_killed_stage_keeps_its_time_and_the_resumed_run_adds_to_it(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", SLOW_STAGE, str(tmp_path)])
    partial = tmp_path / "stages" / "slow.partial.json"
    deadline = time.monotonic() + 60
    spent = 0.0
    while time.monotonic() < deadline and spent < 1.5:
        time.sleep(0.1)
        if partial.exists():
            spent = json.loads(partial.read_text())["seconds"]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    spent = json.loads(partial.read_text())["seconds"]
    assert spent >= 1.5
    assert not (tmp_path / "stages" / "slow.json").exists()  # not complete

    timings = run_stages(
        [Stage("slow", lambda: time.sleep(0.3), {"n": 1})], tmp_path, stream=io.StringIO()
    )
    assert timings["slow"]["attempts"] == 2
    assert timings["slow"]["seconds"] >= spent + 0.3
    marker = json.loads((tmp_path / "stages" / "slow.json").read_text())
    assert marker["seconds"] == timings["slow"]["seconds"] and marker["attempts"] == 2
    assert not partial.exists()


def test_an_earlier_attempt_with_other_settings_does_not_count(tmp_path: Path):
    (tmp_path / "stages").mkdir()
    stale = {"hash": "0" * 12, "seconds": 1000.0, "attempts": 3}
    (tmp_path / "stages" / "s.partial.json").write_text(json.dumps(stale))
    timings = run_stages([Stage("s", lambda: None, {"n": 1})], tmp_path, stream=io.StringIO())
    assert timings["s"]["seconds"] < 10 and timings["s"]["attempts"] == 1


def test_the_worker_count_is_in_no_stage_hash_but_the_scale_is(tmp_path):
    import dataclasses

    from gazedrive.machine import usable_cores
    from gazedrive.reproduce.pipeline import build_stages
    from gazedrive.reproduce.scales import SCALES

    scale = SCALES["default"]
    assert 1 <= scale.workers == usable_cores() <= (os.cpu_count() or 1)

    def settings(s):
        return [(stage.name, stage.settings) for stage in build_stages(s, tmp_path)]

    one, many = (dataclasses.replace(scale, workers=n) for n in (1, 7))
    assert settings(one) == settings(many)
    assert all("workers" not in stage_settings for _, stage_settings in settings(one))
    # A setting that changes outputs does reach every stage's hash.
    fewer = dataclasses.replace(scale, episodes=scale.episodes + 5)
    assert all(a != b for (_, a), (_, b) in zip(settings(one), settings(fewer), strict=True))
