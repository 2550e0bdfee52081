"""Speed of the hood-camera renderer against CarRacing's own top-down step, in one run.

Prints ms per hood render (several sizes / supersampling factors) beside ms per
``env.step`` (physics plus CarRacing's own top-down render of the observation), the ratio
(target ≤ 2×), and frames/s of an oracle recording loop with either camera. In hood mode the
env still renders its top-down observation inside ``step``; the hood frame is extra work.

    python benchmarks/hood.py [--steps 400] [--out hood_benchmark.txt]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

from gazedrive.io import atomic_write
from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.hood_camera import HoodCamera, HoodRenderer
from gazedrive.sim.oracle import PurePursuitOracle

CONFIGS = [(96, 1), (96, 2), (96, 4), (227, 2), (227, 4)]  # (size, supersample)


def per_call(steps: int, seed: int) -> tuple[list[float], dict[tuple[int, int], list[float]]]:
    """Time env.step and every hood renderer on the same states, step by step."""
    renderers = {c: HoodRenderer(HoodCamera(c[0], c[0]), supersample=c[1]) for c in CONFIGS}
    sim = CarRacingSimulator(max_steps=steps + 10)
    sim.reset(seed)
    oracle = PurePursuitOracle(sim.track())
    env = sim.env.unwrapped
    for r in renderers.values():
        r.render(env)  # build each renderer's per-track cache outside the timings
    step_ms: list[float] = []
    hood_ms: dict[tuple[int, int], list[float]] = {c: [] for c in CONFIGS}
    for _ in range(steps):
        action = oracle.act(sim.car_state()).action
        t0 = time.perf_counter()
        result = sim.step(action)
        step_ms.append((time.perf_counter() - t0) * 1e3)
        for c, r in renderers.items():
            t0 = time.perf_counter()
            r.render(env)
            hood_ms[c].append((time.perf_counter() - t0) * 1e3)
        if result.terminated or result.truncated:
            break
    sim.close()
    return step_ms, hood_ms


def recording_fps(steps: int, seed: int, camera: HoodCamera | None) -> float:
    """Frames/s of an oracle recording loop (act, step, keep the frame), top-down or hood."""
    renderer = HoodRenderer(camera) if camera else None
    sim = CarRacingSimulator(max_steps=steps + 10)
    sim.reset(seed)
    oracle = PurePursuitOracle(sim.track())
    env = sim.env.unwrapped
    frames = []
    t0 = time.perf_counter()
    for _ in range(steps):
        result = sim.step(oracle.act(sim.car_state()).action)
        frames.append(renderer.render(env) if renderer else result.frame.copy())
    elapsed = time.perf_counter() - t0
    sim.close()
    return len(frames) / elapsed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="steps per measurement")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="also write the report to this text file")
    args = parser.parse_args()

    step_ms, hood_ms = per_call(args.steps, args.seed)
    step_med = statistics.median(step_ms)
    lines = [
        "gazedrive hood-camera benchmark",
        f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}",
        f"{len(step_ms)} steps of CarRacing-v3 seed {args.seed}, oracle driving; "
        "median (mean) ms per call, measured interleaved on the same states",
        "",
        f"{'what':34s} {'median ms':>10s} {'mean ms':>8s} {'vs step':>8s}",
        f"{'env.step (physics + top-down)':34s} {step_med:10.2f} {np.mean(step_ms):8.2f} "
        f"{1.0:7.2f}×",
    ]
    for (size, ss), times in hood_ms.items():
        med = statistics.median(times)
        label = f"hood render {size}×{size}, supersample {ss}"
        lines.append(f"{label:34s} {med:10.2f} {np.mean(times):8.2f} {med / step_med:7.2f}×")
    default = statistics.median(hood_ms[(96, 4)])
    lines += [
        "",
        f"default hood frame (96×96, supersample 4): {default / step_med:.2f}× a top-down step "
        f"(target ≤ 2×): {'met' if default <= 2 * step_med else 'NOT met'}",
        "",
        "recording loop (oracle act + env.step + keep the frame), frames/s, best of 2:",
    ]
    top = max(recording_fps(args.steps, args.seed, None) for _ in range(2))
    hood = max(recording_fps(args.steps, args.seed, HoodCamera()) for _ in range(2))
    big = max(recording_fps(args.steps, args.seed, HoodCamera(227, 227)) for _ in range(2))
    lines += [
        f"  top-down 96×96   {top:7.1f} fps",
        f"  hood 96×96       {hood:7.1f} fps  ({hood / top:.2f}× the top-down rate)",
        f"  hood 227×227     {big:7.1f} fps  ({big / top:.2f}× the top-down rate)",
    ]
    report = "\n".join(lines) + "\n"
    print(report, end="")
    if args.out:
        atomic_write(args.out, lambda p: p.write_text(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
