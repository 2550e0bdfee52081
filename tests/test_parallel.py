"""The local Executor keeps its worker processes from one map to the next, and drops them
when a map fails or is abandoned (no queued job of a failed map may run on)."""

from __future__ import annotations

import os

import pytest

from gazedrive import parallel
from gazedrive.parallel import Executor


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
