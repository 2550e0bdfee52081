"""Many drives at once, in lockstep: :func:`run_groups` cuts the tracks into groups, and each
worker process steps a group's simulators together and runs its copy of the policy once per
step on the group's (N, H, W, 3) frames and speeds, answering N actions.

Closed-loop evaluation and DAgger rollouts both need "drive these tracks with this policy".
One track at a time runs a batch-1 network 1000 times per track; a group batches it, and no
worker ever waits for another. (``benchmarks/lockstep_central.py`` keeps the variant whose
policy runs in the calling process, as a tested reference.)

A policy comes as a :class:`gazedrive.policy_factory.PolicyFactory`, which each worker calls once;
its ``history``, ``takes_gaze`` and ``make_env`` say what the drives give the policy and
through which env (the contract is written there, once).

Each drive also carries the oracle of :mod:`gazedrive.sim.oracle`: it gives the label of
every visited state (DAgger's expert), and with probability ``beta`` per step its action is
the one executed instead of the policy's (DAgger's mixture policy; ``beta=1`` is the oracle
driving alone, the reference row). A drive records its episode (the same columns as
``collect``) when ``record_to`` is set, written by the worker when the drive ends.

A driver with a frame history (K frames, stride s; the factory's ``history``) gets each
drive's last frames stacked, (N, K, H, W, 3), from a
:class:`gazedrive.data.frames.FrameHistory` per drive.

The results of a drive depend only on the actions the policy returns for that drive's
frames, never on the other drives, the number of workers or the batch composition (for a
network policy, a batch changes its float results only in the last bits).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import asdict

import numpy as np
from tqdm import tqdm

from gazedrive.parallel import Executor, require_folder
from gazedrive.policy_factory import PolicyFactory
from gazedrive.sim.drive import Drive, DriveSpec, EnvFactory
from gazedrive.sim.oracles import DEFAULT_ORACLE, default_params

# (frames (N, H, W, 3) uint8 — (N, K, H, W, 3) with a frame history —, speeds (N,) float32
# world units/s) → actions (N, 3)
BatchPolicy = Callable[[np.ndarray, np.ndarray], np.ndarray]


class DriveGroup:
    """The drives one worker holds. The same object runs in-process (workers=1) or behind a
    pipe in a worker process, so both paths execute the same code."""

    def __init__(
        self,
        specs: list[dict],
        camera: str,
        frame_size: int,
        oracle: dict,
        history: tuple[int, int] = (1, 1),
        make_env: EnvFactory | None = None,
        looks: bool = True,
        oracle_name: str = DEFAULT_ORACLE,
    ) -> None:
        self.drives = [
            Drive(DriveSpec(**s), camera, frame_size, oracle, tuple(history), make_env, oracle_name)
            for s in specs
        ]
        if not looks and make_env is None:
            # Nobody looks at these frames (the oracle drives on the car's pose): the bare
            # camera env steps without drawing them, unless the drive records its episode.
            for drive in self.drives:
                drive.base.draw_frames = drive.recorder is not None
        self.results: list[dict | None] = [None] * len(self.drives)

    def active(self) -> list[int]:
        return [i for i, d in enumerate(self.drives) if not d.done]

    def observe(self) -> tuple[list[int], np.ndarray, np.ndarray]:
        live = self.active()
        if not live:
            return live, np.zeros((0, 1, 1, 3), np.uint8), np.zeros(0, np.float32)
        frames = np.stack([self.drives[i].observation for i in live])
        speeds = np.array([self.drives[i].speed for i in live], np.float32)
        return live, frames, speeds

    def gaze(self) -> np.ndarray:
        """Where the live drives' envs say the eye is, (N, 2) pixel (col, row); NaN where an
        env gives no gaze (in :meth:`observe`'s order)."""
        return np.stack([self.drives[i].gaze for i in self.active()]).reshape(-1, 2)

    def step(self, actions: np.ndarray | None) -> tuple[list[int], np.ndarray, np.ndarray]:
        """Step every live drive (``actions`` in the order :meth:`observe` gave), finish the
        ones that ended, and return the next observation."""
        for k, i in enumerate(self.active()):
            drive = self.drives[i]
            drive.step(None if actions is None else actions[k])
            if drive.done:
                self.results[i] = drive.finish()
        return self.observe()

    def close(self) -> list[dict | None]:
        """The results in the order of the specs (None for a drive cut short)."""
        for i, drive in enumerate(self.drives):  # drives cut short by an interruption
            if self.results[i] is None:
                drive.env.close()
        return self.results


def summarise(results: list[dict]) -> dict:
    keys = ("reward", "lap_fraction", "off_road_fraction")
    summary = {k: float(np.mean([r[k] for r in results])) for k in keys}
    summary["laps_finished"] = int(sum(r["lap_finished"] for r in results))
    summary["tracks"] = len(results)
    return summary


# --- batched per worker ------------------------------------------------------------------

GROUP_SIZE = 5  # most tracks per group: a group's frames are one policy batch
MIN_GROUPS = 2  # at least this many groups where there are that many tracks: 2 cores busy


def _run_group(
    args: tuple[
        list[dict], str, int, dict, PolicyFactory | None, tuple[int, int], EnvFactory | None, str
    ],
) -> list[dict]:
    """A worker drives one group of tracks to the end, the policy batched over the group."""
    specs, camera, frame_size, oracle, make_policy, history, make_env, oracle_name = args
    for root in {s["record_to"] for s in specs if s.get("record_to")}:
        require_folder(root)  # on a Ray node: the shared dataset folder
    looks = make_policy is not None
    group = DriveGroup(
        specs, camera, frame_size, oracle, history, make_env, looks=looks, oracle_name=oracle_name
    )
    policy = make_policy() if looks else None
    takes_gaze = looks and make_policy.takes_gaze
    live, frames, speeds = group.observe()
    while live:
        actions = None
        if policy is not None:
            raw = policy(frames, speeds, group.gaze()) if takes_gaze else policy(frames, speeds)
            actions = _checked(raw, len(live))
        live, frames, speeds = group.step(actions)
    return group.close()


def _checked(actions: np.ndarray, n: int) -> np.ndarray:
    actions = np.asarray(actions, np.float32)
    if actions.shape != (n, 3) or not np.all(np.isfinite(actions)):
        raise ValueError(f"the policy must return finite ({n}, 3) actions, got {actions.shape}")
    return actions


def group_starts(n: int, group_size: int | None = None) -> list[int]:
    """Where each group of ``n`` drives starts. An explicit ``group_size`` cuts groups of
    that size; by default, groups of at most :data:`GROUP_SIZE` but at least
    :data:`MIN_GROUPS` of them where there are that many drives, of sizes as equal as
    possible (6 drives: 3 + 3, not 5 + 1, so that two workers share the work). The groups
    depend only on ``n``, never on the number of workers, so the results do not either."""
    if group_size is not None:
        return list(range(0, n, max(1, int(group_size))))
    groups = max(-(-n // GROUP_SIZE), min(n, MIN_GROUPS))
    return [round(k * n / groups) for k in range(groups)] if n else []


# One closed-loop job: the drives of one policy (None: the oracle drives).
Job = tuple[Sequence[DriveSpec], PolicyFactory | None]


def run_groups(
    specs: Sequence[DriveSpec],
    make_policy: PolicyFactory | None,
    camera: str = "top",
    frame_size: int = 96,
    workers: int = 1,
    oracle: dict | None = None,
    progress: bool = True,
    desc: str = "closed loop",
    group_size: int | None = None,
    history: tuple[int, int] | None = None,
    ray: str | None = None,
    make_env: EnvFactory | None = None,
    oracle_name: str = DEFAULT_ORACLE,
) -> list[dict]:
    """Drive every spec; returns one result dict per spec, in the specs' order.

    The specs are cut into groups (:func:`group_starts`), in order; each worker process
    builds the policy once per group (``make_policy()``; None: the oracle drives) and
    drives the group to the end, stepping its tracks in lockstep with one policy call per
    step on the group's frames. Unlike the central lockstep (``benchmarks/lockstep_central.py``)
    no process waits for another and no frame crosses a pipe; the groups are the same
    whatever ``workers`` is, so the results are too. ``history`` (K, stride) overrides the
    factory's frame history and ``make_env`` its env factory (default: the factory's own,
    :class:`gazedrive.policy_factory.PolicyFactory`; the oracle: one frame, the bare camera env).
    ``ray`` (auto, an address or local) runs the groups as tasks on a Ray
    cluster instead of ``workers`` processes (:class:`gazedrive.parallel.Executor`): the
    same groups, so the same results. ``oracle_name`` and ``oracle`` (its params; None: its
    defaults) pick the expert (:func:`gazedrive.sim.oracles.make_oracle`).
    """
    options = {"oracle": oracle, "progress": progress, "desc": desc, "ray": ray}
    (results,) = run_jobs(
        [(specs, make_policy)],
        camera,
        frame_size,
        workers,
        **options,
        group_size=group_size,
        history=history,
        make_env=make_env,
        oracle_name=oracle_name,
    )
    return results


def run_jobs(
    jobs: Sequence[Job],
    camera: str = "top",
    frame_size: int = 96,
    workers: int = 1,
    oracle: dict | None = None,
    progress: bool = True,
    desc: str = "closed loop",
    group_size: int | None = None,
    history: tuple[int, int] | None = None,
    ray: str | None = None,
    make_env: EnvFactory | None = None,
    oracle_name: str = DEFAULT_ORACLE,
) -> list[list[dict]]:
    """:func:`run_groups` for several policies at once, on one pool: the groups of every
    job are queued together, so the workers stay busy across drivers (one driver's 3 tracks
    alone would leave a core idle) and the pool starts once. Returns each job's results, in
    the jobs' order; each job's groups are those :func:`run_groups` would cut for it alone,
    so its results are the same. ``history``/``make_env`` apply to every job (default:
    each factory's own attributes)."""
    executor = Executor(max(1, int(workers)), ray)
    oracle = oracle or default_params(oracle_name)
    tasks, owners = [], []
    for j, (specs, make_policy) in enumerate(jobs):
        own = make_policy or PolicyFactory()  # the oracle: the contract's defaults
        steps, env = tuple(history or own.history), make_env or own.make_env
        starts = group_starts(len(specs), group_size)
        for a, b in itertools.pairwise([*starts, len(specs)]):
            group = [asdict(s) for s in specs[a:b]]
            tasks.append((group, camera, frame_size, oracle, make_policy, steps, env, oracle_name))
            owners.append(j)
    out: list[list[dict | None]] = [[] for _ in jobs]
    total = sum(len(specs) for specs, _ in jobs)
    with tqdm(total=total, desc=desc, unit="track", disable=not progress) as bar:
        for owner, results in zip(owners, executor.map(_run_group, tasks), strict=True):
            out[owner] += results
            bar.update(len(results))
    for (specs, _), results in zip(jobs, out, strict=True):
        for spec, result in zip(specs, results, strict=True):
            if result is None:
                raise RuntimeError(f"track {spec.seed} did not finish")
    return out  # type: ignore[return-value]
