"""Collection throughput: frames/s with 1 worker and with 2 workers, measured in one run.

    python benchmarks/collect.py [--episodes 6] [--steps 400]

It also records the same episodes with the hood camera (1 worker) beside top-down.

Both runs record the same episodes through `gazedrive.sim.collect.collect` (simulator,
oracle, compression and atomic writes included), so the ratio is the parallel speed-up a
user gets from `--workers 2`.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from gazedrive.sim.collect import CollectConfig, collect


def frames_per_second(config: CollectConfig, workers: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        index = collect(config, Path(tmp) / "ds", workers=workers, progress=False)
        elapsed = time.perf_counter() - start
    return float(index["length"].sum()) / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    config = CollectConfig(episodes=args.episodes, max_steps=args.steps)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(f"workload: {args.episodes} episodes x {args.steps} steps, top-down camera")
    one = frames_per_second(config, 1)
    print(f"1 worker : {one:7.1f} frames/s")
    two = frames_per_second(config, 2)
    print(f"2 workers: {two:7.1f} frames/s")
    print(f"ratio 2/1: {two / one:.2f}x")
    hood = frames_per_second(
        CollectConfig(episodes=args.episodes, max_steps=args.steps, camera="hood"), 1
    )
    print(
        f"hood camera, 1 worker: {hood:7.1f} frames/s ({hood / one:.2f}x the top-down rate; "
        f"cost per frame {one / hood:.2f}x)"
    )


if __name__ == "__main__":
    main()
