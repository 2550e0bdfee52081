"""The one contract of every closed-loop policy: a picklable factory each simulator worker
calls once for the batch policy it steps its drives with.

Layer 0, below both ``sim`` (which reads the contract) and ``models`` / ``train`` (whose
driver runs and perfect-gaze bound fill it), so neither has to import the other.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable
from typing import Any


class PolicyFactory:
    """What a closed-loop drive is given instead of a policy: a picklable factory that each
    worker calls once (``factory()``) for the batch policy it then steps its drives with
    (:func:`gazedrive.sim.lockstep.run_groups`). The one contract of every closed-loop
    policy — a driver run's (``gazedrive.models.pipeline.RunPolicy``, ``...backend.BackendPolicy``),
    the perfect-gaze bound's (``gazedrive.train.policy.PerfectGazePolicy``), a test's —
    written once, here, below both ``sim`` (which reads it) and ``models`` (which fills it):

    - ``history``: (K, stride), the frames per sample the policy takes; (1, 1) is one frame,
      (N, H, W, 3), else each drive's last frames stacked, (N, K, H, W, 3), oldest first;
    - ``takes_gaze``: the policy also takes each frame's gaze point, (frames, speeds,
      gaze (N, 2) pixel (col, row), NaN for none) → actions, instead of (frames, speeds);
    - ``make_env``: the env factory of its drives (``gazedrive.sim.drive.EnvFactory``, one
      whose ``info`` carries ``gaze`` for a policy that takes it); None: the bare camera env.

    A subclass sets those it changes and implements :meth:`build`; calling the factory
    first puts torch on one thread in a worker process (the workers are one per core, so
    more threads would only fight over them), then builds. In the calling process (one
    worker: no pool) the thread count is left as it is.
    """

    history: tuple[int, int] = (1, 1)
    takes_gaze: bool = False
    make_env: Callable[..., Any] | None = None

    def __call__(self) -> Callable[..., Any]:
        if mp.parent_process() is not None:  # a worker: one thread per process
            import torch  # here, not at the top: collection's jobs need no torch

            torch.set_num_threads(1)
        return self.build()

    def build(self) -> Callable[..., Any]:
        """The batch policy: (frames, speeds[, gaze]) → actions (N, 3)."""
        raise NotImplementedError
