"""The local Executor keeps its worker processes from one map to the next, and drops them
when a map fails or is abandoned (no queued job of a failed map may run on); a worker that
dies fails the map in one line instead of hanging it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from fixtures.processes import children, running
from gazedrive import parallel
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.parallel import Executor
from gazedrive.sim.collect import CollectConfig, collect


def _pid(_: int) -> int:
    return os.getpid()


def _fail_on_two(x: int) -> int:
    if x == 2:
        raise ValueError("job 2 fails")
    return x


@pytest.fixture
def fresh_pools():
    parallel.shutdown_pools()
    yield
    parallel.shutdown_pools()


def test_workers_are_kept_between_maps(fresh_pools):
    first = set(Executor(2).map(_pid, range(8)))
    second = set(Executor(2).map(_pid, range(8)))
    assert os.getpid() not in first  # spawned workers, not this process
    assert second <= first and len(first) <= 2
    parallel.shutdown_pools()
    assert not set(Executor(2).map(_pid, range(8))) & first  # started anew


def test_a_failed_map_drops_its_pool_and_the_next_map_works(fresh_pools):
    before = set(Executor(2).map(_pid, range(4)))
    with pytest.raises(ValueError, match="job 2 fails"):
        list(Executor(2).map(_fail_on_two, range(6)))
    assert not parallel._POOLS
    assert list(Executor(2).map(_fail_on_two, [0, 1, 3])) == [0, 1, 3]
    assert not set(Executor(2).map(_pid, range(4))) & before


def test_a_map_stopped_early_drops_its_pool(fresh_pools):
    results = Executor(2).map(_pid, range(20))
    next(results)
    results.close()  # the caller stopped reading: the rest must not run on
    assert not parallel._POOLS


def test_a_pool_has_no_more_workers_than_jobs(fresh_pools):
    # Many cores, few jobs (a 3-episode collect on 16 cores): 3 processes start, not 16.
    assert len(set(Executor(16).map(_pid, range(3)))) <= 3
    assert [key[0] for key in parallel._POOLS] == [3]


def _die(x: int) -> int:
    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)  # what the OOM killer does
    return x


def test_a_killed_worker_fails_the_map_in_one_line(fresh_pools):
    started = time.monotonic()
    with pytest.raises(GazedriveError, match="a worker process died before it finished"):
        list(Executor(2).map(_die, range(6)))
    assert time.monotonic() - started < 60  # multiprocessing.Pool waited here for ever
    assert not parallel._POOLS
    assert list(Executor(2).map(_die, [0, 2])) == [0, 2]  # the next map starts anew


@pytest.mark.timeout(240)
def test_a_worker_killed_mid_drive_fails_collect_and_resume_finishes(fresh_pools, tmp_path):
    # A real collect with two simulator workers; one is killed while it drives.
    config = CollectConfig(episodes=3, max_steps=300, camera="top")
    out = tmp_path / "ds"
    before = children(os.getpid())
    errors: list[BaseException] = []

    def run() -> None:
        try:
            collect(config, out, workers=2, progress=False)
        except BaseException as exc:  # handed to the test's thread below
            errors.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out / "data").is_dir():
        time.sleep(0.1)  # the workers are up and driving once the dataset folder exists
    time.sleep(1.0)
    workers = sorted(children(os.getpid()) - before)
    assert workers, "no worker process was started"
    os.kill(workers[-1], signal.SIGKILL)
    thread.join(120)
    assert not thread.is_alive(), "collect hung after its worker was killed"
    assert len(errors) == 1 and isinstance(errors[0], GazedriveError), errors
    assert "worker process died" in str(errors[0])
    # Nothing half-written: a resume records what is missing and the dataset is whole.
    collect(config, out, workers=1, resume=True, progress=False)
    assert DatasetReader(out).episode_indices() == [0, 1, 2]


SCRIPT = """
from gazedrive.parallel import Executor

def double(x):
    return 2 * x

print(list(Executor(2).map(double, [1, 2, 3])))
"""


@pytest.mark.parametrize("how", ["file", "stdin"])
def test_a_script_without_the_main_guard_is_told_how_to_fix_it(tmp_path, how):
    # Spawned workers import the caller's main module: without the guard each one starts
    # a pool of its own while it bootstraps (a file), or cannot find `double` (stdin).
    script = tmp_path / "no_guard.py"
    script.write_text(SCRIPT)
    argv = [sys.executable, str(script)] if how == "file" else [sys.executable, "-"]
    done = subprocess.run(
        argv,
        input=None if how == "file" else SCRIPT,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert done.returncode != 0
    assert 'if __name__ == "__main__":' in done.stderr
    assert "a worker process died before it finished its job" in done.stderr


ORPHAN_SCRIPT = """
import os, sys, time
from pathlib import Path
from gazedrive.parallel import Executor

def job(folder):
    # A file, not a line on stdout: a library's banner or a blank line there is not a pid.
    Path(folder, f"worker-{os.getpid()}").touch()
    time.sleep(120)
    return folder

if __name__ == "__main__":
    list(Executor(2).map(job, [sys.argv[1]] * 2))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl is Linux's")
def test_workers_end_when_their_parent_is_killed_outright(tmp_path):
    """A parent killed with SIGKILL cannot end its pool; its workers must not go on writing
    into a folder a resumed run has cleaned (the kernel sends them SIGTERM)."""
    script = tmp_path / "orphans.py"
    script.write_text(ORPHAN_SCRIPT)
    folder = tmp_path / "workers"
    folder.mkdir()
    proc = subprocess.Popen([sys.executable, str(script), str(folder)])
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(list(folder.iterdir())) < 2:
            time.sleep(0.1)
        workers = [int(path.name.removeprefix("worker-")) for path in folder.iterdir()]
        assert len(workers) == 2 and all(running(pid) for pid in workers)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.time() + 20
        while time.time() < deadline and any(running(pid) for pid in workers):
            time.sleep(0.1)
    finally:  # a failed assertion must not leave the parent (and its workers) running
        proc.kill()
        proc.wait()
    assert not any(running(pid) for pid in workers)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a subreaper is Linux's")
def test_the_suite_adopts_an_orphan_so_it_can_end_it_at_the_close():
    """tests/fixtures/processes.py: a grandchild whose parent exits is re-parented to the
    pytest process (not init), where the session's close finds and kills it."""
    from fixtures.processes import descendants

    # The grandchild must not hold the captured pipes open, or run() would wait it out.
    start_sleeper = (
        "import subprocess as s; "
        "print(s.Popen(['sleep', '60'], stdout=s.DEVNULL, stderr=s.DEVNULL).pid)"
    )
    middle = subprocess.run(
        [sys.executable, "-c", start_sleeper],
        capture_output=True,
        text=True,
        check=True,
    )
    orphan = int(middle.stdout)
    try:
        assert orphan in descendants()  # its parent is gone: only adoption makes it ours
    finally:
        os.kill(orphan, signal.SIGKILL)
        os.waitpid(orphan, 0)


STUCK_WORKER_SCRIPT = """
import os, signal, sys, time
from pathlib import Path
from gazedrive.parallel import Executor

def deaf_to_sigterm():
    signal.signal(signal.SIGTERM, signal.SIG_IGN)

def job(folder):
    Path(folder, f"worker-{os.getpid()}").touch()
    time.sleep(1)
    return folder

if __name__ == "__main__":
    folder = sys.argv[1]
    list(Executor(2, initializer=deaf_to_sigterm).map(job, [folder] * 2))
    # One worker dies outright; the other cannot be stopped by SIGTERM. The pool is kept.
    os.kill(int(sorted(os.listdir(folder))[0].removeprefix("worker-")), signal.SIGKILL)
    time.sleep(1)
    print("exiting", flush=True)
"""


def test_a_kept_pool_with_a_worker_that_will_not_stop_lets_the_program_exit(tmp_path):
    """concurrent.futures joins every executor's workers before the interpreter exits; a
    worker that SIGTERM does not end (here: it ignores it; in CI: one waiting on a queue
    lock a dead sibling held) hung the exit for ever, and CI with it. Pools end first now,
    and a worker SIGTERM did not end is killed."""
    script = tmp_path / "stuck.py"
    script.write_text(STUCK_WORKER_SCRIPT)
    folder = tmp_path / "workers"
    folder.mkdir()
    done = subprocess.run(
        [sys.executable, str(script), str(folder)], capture_output=True, text=True, timeout=60
    )
    assert done.stdout.strip() == "exiting", done.stderr
    assert done.returncode == 0, done.stderr
    assert len(list(folder.iterdir())) == 2
