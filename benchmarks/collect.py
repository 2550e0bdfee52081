"""Collection throughput: frames/s with 1 worker and with 2 workers, measured in one run.

    python benchmarks/collect.py [--episodes 6] [--steps 400]
    python benchmarks/collect.py --ray [--repeats 2]   # Ray beside the local pool

It also records the same episodes with the hood camera (1 worker) beside top-down.
With --ray it instead records them with the local pool of 2 processes and as tasks on a
local Ray instance of 2 CPUs (started before timing; its start-up is printed apart), the
two alternated --repeats times, and prints the ratio Ray / pool of the best runs.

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

from gazedrive.machine import describe
from gazedrive.sim.collect import CollectConfig, collect


def frames_per_second(config: CollectConfig, workers: int, ray: str | None = None) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        index = collect(config, Path(tmp) / "ds", workers=workers, progress=False, ray=ray)
        elapsed = time.perf_counter() - start
    return float(index["length"].sum()) / elapsed


def ray_beside_pool(config: CollectConfig, repeats: int) -> None:
    import ray

    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    print(
        f"Ray {ray.__version__}: local instance of 2 CPUs started in "
        f"{time.perf_counter() - start:.1f} s (not in the rates below)"
    )
    pool, on_ray = [], []
    for i in range(repeats):
        pool.append(frames_per_second(config, 2))
        on_ray.append(frames_per_second(config, 2, ray="auto"))
        print(
            f"run {i + 1}: pool of 2 processes {pool[-1]:7.1f} frames/s, "
            f"Ray (2 CPUs) {on_ray[-1]:7.1f} frames/s"
        )
    ray.shutdown()
    best_pool, best_ray = max(pool), max(on_ray)
    print(f"best: pool {best_pool:7.1f} frames/s, Ray {best_ray:7.1f} frames/s")
    print(f"ratio Ray/pool: {best_ray / best_pool:.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--ray", action="store_true", help="Ray beside the local pool")
    parser.add_argument("--repeats", type=int, default=2, help="alternations with --ray")
    args = parser.parse_args()
    config = CollectConfig(episodes=args.episodes, max_steps=args.steps)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(f"cpu: {describe()}")
    print(f"workload: {args.episodes} episodes x {args.steps} steps, top-down camera")
    if args.ray:
        ray_beside_pool(config, args.repeats)
        return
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
