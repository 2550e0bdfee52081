"""Shared fixtures: small real datasets made with the real simulator, once per test session."""

from __future__ import annotations

import os
import tempfile

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
# Machine timings (--precision auto's) go to a cache of this test session, not the user's.
os.environ.setdefault("GAZEDRIVE_CACHE_DIR", tempfile.mkdtemp(prefix="gazedrive-test-cache-"))

import pytest

from fixtures.datasets import make_dataset
from fixtures.processes import become_subreaper, end_leftovers
from gazedrive.data.reader import DatasetReader

_LEFTOVERS: dict[int, str] = {}


def pytest_sessionstart(session) -> None:
    """Adopt orphaned descendants (fixtures/processes.py). Then compile the hood camera's
    rasteriser (numba, cached beside its source) before any test starts a process: on a
    fresh checkout the first compile takes ~20 s, and a CLI subprocess or pool worker
    waiting on it would run into its test's timeouts."""
    from gazedrive.sim.cameras import CameraView

    become_subreaper()
    view = CameraView("hood", 16)
    sim = view.simulator(2)
    try:
        view.frame(sim, sim.reset(0))
    finally:
        sim.close()


def pytest_sessionfinish(session, exitstatus) -> None:
    """End the kept worker pools, then kill whatever a test left running: a process that
    outlives the suite holds CI's output open and CI never ends."""
    from gazedrive.parallel import shutdown_pools

    shutdown_pools()
    _LEFTOVERS.update(end_leftovers())


def pytest_terminal_summary(terminalreporter) -> None:
    if _LEFTOVERS:
        terminalreporter.section("processes the tests left running (killed)")
        for pid, command in sorted(_LEFTOVERS.items()):
            terminalreporter.write_line(f"{pid}: {command}")


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> DatasetReader:
    """5 episodes × 150 frames (episode 4 is the test split). Treat as read-only: a test that
    writes gaze, sync or saliency outputs into it writes into ``copy_dataset(tiny_dataset,
    tmp_path / "ds")`` (tests/fixtures/datasets.py) instead."""
    # The pursuit oracle's drives: 150 calm frames each, on which a one-epoch driver of the
    # tests learns an action that depends on its inputs. The racing oracle's (the default)
    # open at full throttle and lock, and a one-epoch driver of the speed tests came out
    # constant; `reproduce --scale test` and the racing oracle's own tests drive it.
    return make_dataset(tmp_path_factory.mktemp("tiny") / "ds", oracle_name="pursuit")
