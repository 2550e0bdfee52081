"""Where the simulator jobs run: map a picklable function over jobs, in order, with N local
processes or on a Ray cluster. Collection and every closed-loop drive (evaluation, DAgger)
go through :class:`Executor`, so there is one code path with two backends.

- local (``ray=None``): ``workers`` spawned processes (pygame/SDL state must not be
  forked), kept for the next map of this process; with one worker or one job, in this
  process. A worker that dies (killed, crashed in Box2D, or unable to import the caller's
  main module) fails the map at once with one line saying so: the processes are a
  ``concurrent.futures`` pool, which reports a broken pool, where ``multiprocessing.Pool``
  replaced the dead worker and waited for ever on the job it had taken.
- Ray (``ray="auto"``, an address such as ``10.0.0.1:6379`` or ``ray://host:10001``, or
  ``"local"`` for a fresh instance on this machine): one task per job, one CPU each,
  scheduled by Ray over the whole cluster, so ``workers`` is not used. If Ray is already
  initialised in this process (a test's ``ray.init(num_cpus=2)``), that instance is used.

A job's result depends only on the job, so both backends give the same results. Jobs that
write files (episodes) write them where they run: on a cluster of several machines, every
node must see the same paths (the dataset and run folders on a shared filesystem) and have
the same gazedrive installed.

Ray is an optional extra (``pip install 'gazedrive[ray]'``): it is imported only when a
``ray`` address is given, never by ``import gazedrive`` or a local run.
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing as mp
import os
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import field
from pathlib import Path
from typing import Any

from gazedrive.errors import GazedriveError
from gazedrive.io import remove_pending_temporaries
from gazedrive.machine import usable_cores

INSTALL_HINT = "pip install 'gazedrive[ray]'"
PR_SET_PDEATHSIG = 1  # prctl(2): the signal a process gets when its parent dies
RAY_HELP = (
    "run the simulator jobs on a Ray cluster: auto (the cluster this machine joined with "
    "`ray start`), an address (HOST:PORT or ray://HOST:10001), or local (a fresh Ray on this "
    f"machine); --workers is then unused. Needs {INSTALL_HINT}, gazedrive on every node and "
    "the folders on a filesystem every node shares"
)


WORKER_DIED = (
    "a worker process died before it finished its job ({reason}). From a script, put the "
    'call under `if __name__ == "__main__":` (the workers are spawned and import the '
    "main module) and pass only functions defined in an importable file (not typed at "
    "`python -`); otherwise the worker was killed (out of memory?) or crashed: its own "
    "message, if any, is above"
)

# Local pools outlive one map: a spawned worker takes about 1.7 s to start and import torch
# and the simulator, and DAgger alone maps 7 times per driver. Kept per (workers,
# initializer), ended at exit or when a map fails.
_POOLS: dict[tuple[int, Callable[[], None] | None], ProcessPoolExecutor] = {}


def _pool(workers: int, initializer: Callable[[], None] | None) -> ProcessPoolExecutor:
    key = (workers, initializer)
    if key not in _POOLS:
        ctx = mp.get_context("spawn")  # pygame/SDL state must not be forked
        _POOLS[key] = ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_start_worker, initargs=(initializer, os.getpid())
        )
    return _POOLS[key]


# --- how a worker ends when it is told to --------------------------------------------------
#
# A pool is ended (Ctrl-C, SIGTERM, a failed map) by SIGTERM to its workers. By default that
# kills a worker on the spot, and a job half way through an atomic write (an episode's
# frames) leaves its ``.tmp-*`` file behind. So a worker's SIGTERM handler deletes the
# temporary files its unfinished atomic writes hold (gazedrive.io keeps them), then exits at
# once. It raises nothing: an exception raised from a signal handler surfaces wherever the
# worker happens to be, also inside a C callback (numba compiling, Box2D), where Python can
# only print it and go on.


# --- what must not be cut in two: handing jobs to new workers -------------------------------
#
# Starting a spawned worker writes its start-up data down a pipe from this process. An
# interrupt raised half way (the CLI turns SIGTERM into an exception) leaves the new worker
# reading a closed pipe, and it prints an EOFError traceback as it dies. So the CLI's SIGTERM
# handler defers itself while jobs are being handed over (:func:`deferring_interrupts`) and
# raises as soon as the hand-over is done.

_DEFERRING = 0
_DEFERRED: list[Callable[[], None]] = []


@contextlib.contextmanager
def deferring_interrupts() -> Iterator[None]:
    """Run the block whole: an interrupt that :func:`interrupt_or_defer` receives meanwhile is
    raised when it ends."""
    global _DEFERRING
    _DEFERRING += 1
    try:
        yield
    finally:
        _DEFERRING -= 1
        if not _DEFERRING and _DEFERRED:
            pending = _DEFERRED.pop()
            _DEFERRED.clear()
            pending()


def interrupt_or_defer(interrupt: Callable[[], None]) -> None:
    """Call ``interrupt`` (which raises) now, or, inside :func:`deferring_interrupts`, when
    the block ends."""
    if _DEFERRING:
        _DEFERRED.append(interrupt)
    else:
        interrupt()


def _on_sigterm(signum: int, frame: object) -> None:
    remove_pending_temporaries()
    os._exit(128 + signal.SIGTERM)


def _start_worker(initializer: Callable[[], None] | None, parent: int | None = None) -> None:
    signal.signal(signal.SIGTERM, _on_sigterm)
    _end_with_parent(parent)
    if initializer is not None:
        initializer()


def _end_with_parent(parent: int | None) -> None:
    """On Linux, have the kernel send this worker SIGTERM when the process that started it
    dies: a parent killed outright (SIGKILL, the OOM killer) cannot end its pool, and an
    orphaned worker would go on writing an episode into a folder that a resumed run has
    already cleaned of temporary files. (Elsewhere workers end at their next job instead.)"""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if parent is not None and os.getppid() != parent:  # died before prctl took effect
        _on_sigterm(signal.SIGTERM, None)


def _drop_pool(workers: int, initializer: Callable[[], None] | None) -> None:
    """End a pool now: queued jobs are cancelled and running ones stopped (a failed or
    abandoned map, Ctrl-C), as ``multiprocessing.Pool.terminate`` did."""
    pool = _POOLS.pop((workers, initializer), None)
    if pool is None:
        return
    # The executor has no terminate(): its processes (a private but long-stable attribute)
    # are stopped by hand, or a running drive would go on to its end after the error.
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(5)
    # A worker still alive is killed outright: the executor's own thread joins every worker
    # before the interpreter may exit, and one left waiting on the job queue's lock (which
    # an idle sibling held as SIGTERM ended it) would hold the exit for ever.
    for process in processes:
        with contextlib.suppress(Exception):
            if process.is_alive():
                process.kill()
                process.join(5)


def shutdown_pools() -> None:
    """End every kept worker pool (at exit; callable any time, the next map starts anew)."""
    for workers, initializer in list(_POOLS):
        _drop_pool(workers, initializer)


# At exit the pools must end before concurrent.futures joins its executors' threads, which
# it does from threading's exit hooks, ahead of the atexit module's: a kept pool's worker
# that cannot take its stop signal off the queue (see _drop_pool) would hang the exit there.
# threading's hooks run last registered first, so this one runs ahead of concurrent.futures'.
_register_thread_exit = getattr(threading, "_register_atexit", None)
if _register_thread_exit is not None:
    with contextlib.suppress(RuntimeError):  # imported while the interpreter already exits
        _register_thread_exit(shutdown_pools)
atexit.register(shutdown_pools)  # where threading has no such hook, at least at exit


def workers_field(help_text: str) -> Any:
    """A config field for a count of simulator processes: positive, and by default the cores
    this process may use (resolved when the config is made, so a saved config holds the
    number that ran)."""
    return field(
        default_factory=usable_cores,
        metadata={
            "help": help_text,
            "positive": True,
            "default_text": "the cores this process may use",
        },
    )


def require_ray() -> Any:
    """The ``ray`` module, or a GazedriveError saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise GazedriveError(f"--ray needs Ray, which is not installed: {INSTALL_HINT}") from exc
    return ray


def require_folder(path: str | Path) -> Path:
    """``path`` as a folder that exists where this job runs. On a Ray node that does not
    share the driver's filesystem it does not, and writing there would lose the files."""
    folder = Path(path)
    if not folder.is_dir():
        raise GazedriveError(
            f"{folder}: no such folder on {socket.gethostname()}; with --ray every node must "
            "see the output folder (a shared filesystem)"
        )
    return folder


class Executor:
    """Runs ``fn(job)`` for every job and yields the results in the jobs' order."""

    def __init__(
        self,
        workers: int = 1,
        ray: str | None = None,
        initializer: Callable[[], None] | None = None,
        cpus_per_job: int = 1,
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise GazedriveError(f"workers must be a positive whole number, got {workers!r}")
        if ray is not None and (not isinstance(ray, str) or not ray.strip()):
            raise GazedriveError(f"--ray must be auto, local or an address, got {ray!r}")
        self.workers, self.ray, self.initializer = workers, ray, initializer
        # The CPUs Ray reserves for each job: 1 for a drive or an episode; a job that runs
        # processes or threads of its own (a whole study run) asks for as many as it uses.
        self.cpus_per_job = cpus_per_job
        if ray is not None:
            require_ray()  # fail before any work starts, not at the first map

    def __repr__(self) -> str:
        where = f"ray={self.ray!r}" if self.ray else f"workers={self.workers}"
        return f"Executor({where})"

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[Any]:
        """``fn(job)`` for each job, in order; ``fn`` and the jobs must pickle."""
        if self.ray is not None:
            return self._map_ray(fn, list(jobs))
        return self._map_local(fn, list(jobs))

    def _map_local(self, fn: Callable[[Any], Any], jobs: list) -> Iterator[Any]:
        if self.workers == 1 or len(jobs) <= 1:
            for job in jobs:
                yield fn(job)
            return
        # No more processes than jobs: 16 cores and 3 episodes start 3 workers, not 16.
        size = min(self.workers, len(jobs))
        pool = _pool(size, self.initializer)
        finished = False
        try:
            try:
                with deferring_interrupts():  # every job handed over (workers started)
                    results = pool.map(fn, jobs)
                yield from results
            except BrokenProcessPool as exc:
                raise GazedriveError(WORKER_DIED.format(reason=exc or "no reason given")) from exc
            finished = True
        finally:
            if not finished:  # an error, Ctrl-C or a caller that stopped early: jobs still
                _drop_pool(size, self.initializer)  # queued must not run on

    def _map_ray(self, fn: Callable[[Any], Any], jobs: list) -> Iterator[Any]:
        ray = require_ray()
        connect(ray, self.ray)
        task = ray.remote(num_cpus=self.cpus_per_job)(_call)
        shared = ray.put(fn)  # any picklable callable, sent once, not once per job
        refs = [task.remote(shared, job) for job in jobs]
        done = 0
        try:
            for ref in refs:
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    # The job's own exception, as the local pool raises it.
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, Exception):
                        raise cause from None
                    raise
                done += 1
                yield result
        finally:
            for ref in refs[done:]:  # an error or Ctrl-C: stop what is still queued
                with contextlib.suppress(Exception):
                    ray.cancel(ref)


def _call(fn: Callable[[Any], Any], job: Any) -> Any:
    """The Ray task: one job. (Ray wraps functions only, not every picklable callable.)"""
    return fn(job)


def connect(ray: Any, address: str) -> None:
    """Join the Ray cluster at ``address`` unless this process already has."""
    if ray.is_initialized():
        return
    try:
        if address == "local":
            ray.init(include_dashboard=False)
        else:
            ray.init(address=address)
    except ConnectionError as exc:
        raise GazedriveError(
            f"--ray {address}: no Ray cluster to connect to ({exc}); start one with "
            "`ray start --head`, pass its address, or use --ray local"
        ) from exc
