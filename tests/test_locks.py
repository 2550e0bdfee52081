"""One writer per folder, and SIGTERM handled as Ctrl-C: real processes, real folders."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fixtures.datasets import copy_dataset
from fixtures.processes import children, command_line, running
from gazedrive.cli import main
from gazedrive.data.reader import DatasetReader
from gazedrive.locks import FolderLock, lock_path

HOLD = """
import sys, time
from gazedrive.locks import FolderLock
FolderLock(sys.argv[1], command="gazedrive test-holder").acquire()
print("held", flush=True)
time.sleep(120)
"""


def hold(folder: Path) -> subprocess.Popen:
    """Another process holding ``folder``'s lock until it is killed."""
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline().strip() == "held"
    return holder


def kill(process: subprocess.Popen) -> None:
    process.kill()
    process.wait(30)


def test_a_second_writer_is_refused_naming_the_holder_and_a_dead_ones_lock_is_taken(
    tiny_dataset, tmp_path, capsys
):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    holder = hold(root)
    try:
        assert main(["gaze", "synth", str(root), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert f"is being written by PID {holder.pid} on " in err and "gazedrive test-holder" in err
        assert err.count("\n") == 1
        assert not (root / "gaze").exists()  # refused before any work
        assert main(["info", str(root)]) == 0  # readers never wait
    finally:
        kill(holder)
    # The holder is gone (killed: its lock file stays behind): the next writer takes over.
    assert lock_path(root).is_file()
    assert main(["gaze", "synth", str(root), "--no-progress"]) == 0
    assert "took over the lock of PID" in capsys.readouterr().err
    assert not lock_path(root).exists()  # released when the verb ended
    assert len(list((root / "gaze").glob("ep_*.parquet"))) == len(DatasetReader(root).episodes)


def test_folders_above_and_inside_a_held_one_are_refused(tiny_dataset, tmp_path, capsys):
    repro = tmp_path / "repro"
    shutil.copytree(tiny_dataset.root, repro / "data")
    holder = hold(repro)  # `reproduce --out repro` writes repro/data too
    try:
        assert main(["sync", str(repro / "data"), "--no-progress"]) == 2
        assert f"the folder above it, {repro}, is being written" in capsys.readouterr().err
    finally:
        kill(holder)
    lock_path(repro).unlink()
    holder = hold(repro / "data")
    try:
        argv = ["reproduce", "--scale", "test", "--out", str(repro)]
        assert main(argv) == 2
        assert f"{repro / 'data'}, inside it, is being written" in capsys.readouterr().err
        assert not (repro / "reproduce.json").exists()
    finally:
        kill(holder)


def test_a_new_folder_is_locked_without_creating_it(tmp_path):
    out = tmp_path / "new" / "run"
    with FolderLock(out) as lock:
        assert lock.path == tmp_path / ".new.gazedrive-lock" and lock.path.is_file()
        assert not (tmp_path / "new").exists()  # a verb that refuses leaves nothing behind
    assert not lock.path.exists()


@pytest.mark.slow  # long end-to-end work (the default suite's 10 minutes)
@pytest.mark.timeout(300)
def test_sigterm_ends_collect_and_its_workers_a_second_writer_is_refused_and_a_rerun_resumes(
    tmp_path,
):
    out = tmp_path / "ds"
    argv = [sys.executable, "-m", "gazedrive.cli", "collect", "--out", str(out)]
    argv += ["--episodes", "4", "--max-steps", "300", "--camera", "top", "--no-progress"]
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    first = subprocess.Popen([*argv, "--workers", "2"], env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / "data").is_dir():
        time.sleep(0.1)
    assert (out / "data").is_dir(), "collect never started writing"
    second = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120)
    assert second.returncode == 2
    assert f"is being written by PID {first.pid} on " in second.stderr
    workers = children(first.pid)
    assert workers, "collect started no worker processes"
    first.send_signal(signal.SIGTERM)
    _, err = first.communicate(timeout=120)
    assert first.returncode == 143, err
    assert "terminated (SIGTERM); finished outputs are kept" in err
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(running(pid) for pid in workers):
        time.sleep(0.1)
    left = [command_line(pid) for pid in workers if running(pid)]
    assert not left, f"processes outlived their collect: {left}"
    assert not lock_path(out).exists()
    resumed = subprocess.run(
        [*argv, "--resume", "--workers", "1"], env=env, capture_output=True, text=True, timeout=240
    )
    assert resumed.returncode == 0, resumed.stderr
    assert DatasetReader(out).episode_indices() == list(range(4))
