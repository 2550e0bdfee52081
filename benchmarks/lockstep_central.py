"""The central lockstep: every worker process steps its share of the tracks, and the policy
runs in the calling process once per step on the frames of all tracks.

Evaluation and DAgger use :func:`gazedrive.sim.lockstep.run_groups` instead (the policy
batched inside each worker: no process waits for another). This path stays, outside the
package, as the reference the grouped one is tested against (tests/eval/test_closed_loop.py) and
as the middle line of ``benchmarks/closed_loop.py``.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

import numpy as np
from tqdm import tqdm

from gazedrive.sim.lockstep import BatchPolicy, DriveGroup, DriveSpec
from gazedrive.sim.oracle import OracleParams


def _serve(conn, specs: list[dict], camera: str, frame_size: int, oracle: dict) -> None:
    """Worker process: build the group, then answer ('step', actions) / ('close',)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the workers
    try:
        group = DriveGroup(specs, camera, frame_size, oracle, oracle_name="pursuit")
        conn.send(("ok", group.observe()))
        while True:
            command, payload = conn.recv()
            if command == "step":
                conn.send(("ok", group.step(payload)))
            else:
                conn.send(("ok", group.close()))
                return
    except Exception as exc:  # report to the parent instead of dying silently
        conn.send(("error", f"{type(exc).__name__}: {exc}"))


class _Remote:
    """The parent's handle on one worker process holding a DriveGroup."""

    def __init__(self, specs: list[dict], camera: str, frame_size: int, oracle: dict) -> None:
        ctx = mp.get_context("spawn")  # pygame/SDL state must not be forked
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_serve, args=(child, specs, camera, frame_size, oracle), daemon=True
        )
        self.process.start()
        child.close()

    def send(self, command: str, payload: Any = None) -> None:
        self.conn.send((command, payload))

    def receive(self) -> Any:
        status, value = self.conn.recv()
        if status != "ok":
            raise RuntimeError(f"closed-loop worker failed: {value}")
        return value

    def stop(self) -> None:
        self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.terminate()


class _Local:
    """The same interface as :class:`_Remote`, in this process."""

    def __init__(self, specs: list[dict], camera: str, frame_size: int, oracle: dict) -> None:
        self.group = DriveGroup(specs, camera, frame_size, oracle, oracle_name="pursuit")
        self.reply: Any = self.group.observe()

    def send(self, command: str, payload: Any = None) -> None:
        self.reply = self.group.step(payload) if command == "step" else self.group.close()

    def receive(self) -> Any:
        return self.reply

    def stop(self) -> None:
        pass


def run_drives(
    specs: Sequence[DriveSpec],
    policy: BatchPolicy | None,
    camera: str = "top",
    frame_size: int = 96,
    workers: int = 1,
    oracle: dict | None = None,
    progress: bool = True,
    desc: str = "closed loop",
) -> list[dict]:
    """Drive every spec in lockstep; returns one result dict per spec, in the specs' order.
    ``policy=None`` lets the oracle drive (as every spec with ``beta=1`` does anyway)."""
    if not specs:
        return []
    oracle = oracle or asdict(OracleParams())
    n_groups = max(1, min(int(workers), len(specs)))
    shares = [list(range(g, len(specs), n_groups)) for g in range(n_groups)]
    kind = _Local if n_groups == 1 else _Remote
    groups = [
        kind([asdict(specs[i]) for i in share], camera, frame_size, oracle) for share in shares
    ]
    results: dict[int, dict] = {}
    longest = max(s.max_steps for s in specs)
    bar = tqdm(total=len(specs), desc=desc, unit="track", disable=not progress)
    try:
        observations = [g.receive() for g in groups]
        for _ in range(longest + 1):
            if not any(len(live) for live, _, _ in observations):
                break
            actions = _batch_actions(policy, observations)
            for g, a in zip(groups, actions, strict=True):
                g.send("step", a)
            observations = [g.receive() for g in groups]
            bar.n = len(specs) - sum(len(live) for live, _, _ in observations)
            bar.refresh()
        for g in groups:
            g.send("close")
        for share, g in zip(shares, groups, strict=True):
            for i, result in zip(share, g.receive(), strict=True):
                if result is None:
                    raise RuntimeError(f"track {specs[i].seed} did not finish")
                results[i] = result
    finally:
        bar.close()
        for g in groups:
            g.stop()
    return [results[i] for i in range(len(specs))]


def _batch_actions(policy: BatchPolicy | None, observations: list) -> list[np.ndarray | None]:
    """One policy call on the frames of every group; split back per group."""
    if policy is None:
        return [None] * len(observations)
    frames = [f for live, f, _ in observations if len(live)]
    speeds = [s for live, _, s in observations if len(live)]
    if not frames:
        return [None] * len(observations)
    actions = np.asarray(policy(np.concatenate(frames), np.concatenate(speeds)), np.float32)
    if actions.shape != (sum(len(f) for f in frames), 3) or not np.all(np.isfinite(actions)):
        raise ValueError(f"the policy must return finite (N, 3) actions, got {actions.shape}")
    out, start = [], 0
    for live, _, _ in observations:
        out.append(actions[start : start + len(live)] if len(live) else None)
        start += len(live)
    return out
