"""Where a closed-loop step goes: one worker's group of tracks, profiled part by part.

One group of tracks driven in this process on one thread, as a ``run_groups`` worker drives
it (hood camera, Model1 with speed input, fp32, untrained weights as in
``benchmarks/closed_loop.py``), as it ran before 2026-12-20 (``before``: PIL's rasteriser,
tile colours re-read one by one, the oracle asked every step; ``closed_loop.before_env``)
and as it runs now (``now``: the compiled rasteriser, the default). Prints the steps/s without the profiler, then
cProfile's time per drive-step split into the parts of a step: Box2D's world step (C), its
contact callbacks into CarRacing's Python listener (tile bookkeeping), the car's Python
dynamics, the rest of CarRacing's step and Gymnasium's wrappers, the hood renderer (the PIL
path split into projection, culling + clipping, PIL's polygon fill, the block reduce and the
per-frame colour re-read), the observation (frame copy, stacking the batch), the policy, the
oracle, the scoring, and what is left. cProfile adds a few µs per Python call, so the Python
parts read high beside the C ones; the unprofiled rate is the one to compare.

    python benchmarks/closed_loop_profile.py [--tracks 5] [--steps 300] [--path before now]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import torch

from closed_loop import CAMERA, SIZE, before_env, make_run  # beside this script
from gazedrive import machine
from gazedrive.eval.closed_loop import held_out_seeds
from gazedrive.io import atomic_write
from gazedrive.models.pipeline import RunPolicy
from gazedrive.sim.lockstep import DriveGroup, DriveSpec
from gazedrive.sim.oracle import OracleParams

# (label, rules, top): a part's time is the sum of its rules' times, a rule ("cum" or "tot",
# file suffix, function) reading the function's cumulative or own time. The top-level parts
# are disjoint and sum, with "the rest", to the whole; the indented ones split the part above.
Rule = tuple[str, str, str]
PARTS: list[tuple[str, list[Rule], bool]] = [
    ("CarRacing step (physics, tiles, reward)", [("cum", "car_racing.py", "step")], True),
    ("  Box2D world step (C)", [("tot", "~", "<built-in method Box2D._Box2D.b2World_Step>")], False),
    ("  contact listener (tile bookkeeping)", [("cum", "car_racing.py", "_contact")], False),
    ("  car dynamics (Python)", [("cum", "car_dynamics.py", "step")], False),
    ("hood renderer", [("cum", "hood_render.py", "render")], True),
    ("  colour re-read / world cache", [("cum", "hood_render.py", "_load_world")], False),
    ("  projection (numpy)", [("cum", "hood_camera.py", "to_camera")], False),
    ("  cull, project, clip, PIL calls", [("cum", "hood_render.py", "_draw_polygons")], False),
    ("    Sutherland–Hodgman clip (Python)", [("cum", "hood_render.py", "_clip")], False),
    ("    PIL polygon fill (C)", [("tot", "~", "<method 'draw_polygon' of 'ImagingDraw' objects>")], False),
    ("  background paste + block reduce", [("cum", "hood_render.py", "_downsample"), ("tot", "~", "<method 'paste' of 'ImagingCore' objects>")], False),
    ("  compiled frame (numba: all of it)", [("cum", "hood_render.py", "_draw_compiled")], False),
    ("policy (Model1 + speed, torch fp32)", [("cum", "pipeline.py", "act")], True),
    ("oracle (pure pursuit)", [("cum", "oracle.py", "act")], True),
    ("scoring (distance to centre line)", [("cum", "drive.py", "distance")], True),
    ("observation (frame copy, speed)", [("cum", "gym_env.py", "_observation")], True),
    ("batch (stack the group's frames)", [("cum", "lockstep.py", "observe")], True),
]  # fmt: skip


def _drive(specs: list[dict], act, path: str) -> tuple[float, int]:
    """One group driven to the end in this process; (seconds, drive-steps)."""
    make_env = before_env if path == "before" else None
    group = DriveGroup(
        specs, CAMERA, SIZE, asdict(OracleParams()), make_env=make_env, oracle_name="pursuit"
    )
    live, frames, speeds = group.observe()
    steps, started = 0, time.perf_counter()
    while live:
        steps += len(live)
        live, frames, speeds = group.step(act(frames, speeds))
    seconds = time.perf_counter() - started
    group.close()
    return seconds, steps


def _part_seconds(stats: pstats.Stats, rules: list[tuple[str, str, str]]) -> float:
    total = 0.0
    for kind, suffix, name in rules:
        for (file, _, func), (_, _, tt, ct, _) in stats.stats.items():  # type: ignore[attr-defined]
            if func == name and file.endswith(suffix):
                total += tt if kind == "tot" else ct
    return total


def profile(path: str, seeds: list[int], steps: int, act) -> list[str]:
    beta = 1e-12 if path == "before" else 0.0  # before: the oracle asked every step
    specs = [asdict(DriveSpec(seed=s, max_steps=steps, beta=beta)) for s in seeds]
    _drive(specs[:1], act, path)  # warm: numba's compiled code, torch's kernels
    seconds, n = _drive(specs, act, path)
    profiler = cProfile.Profile()
    profiler.enable()
    p_seconds, p_n = _drive(specs, act, path)
    profiler.disable()
    stats = pstats.Stats(profiler)
    lines = [
        f"{path}: {n / seconds:.1f} steps/s without the profiler "
        f"({seconds / n * 1e3:.3f} ms a drive-step); profiled {p_seconds / p_n * 1e3:.3f} ms:",
        f"  {'part':46s} {'ms/step':>8s} {'share':>6s}",
    ]
    accounted = 0.0
    for label, rules, top in PARTS:
        part = _part_seconds(stats, rules)
        if part == 0.0 and not top:
            continue  # the other rasteriser's parts
        accounted += part if top else 0.0
        lines.append(f"  {label:46s} {part / p_n * 1e3:8.3f} {part / p_seconds:6.1%}")
    rest = p_seconds - accounted
    lines.append(f"  {'the rest (wrappers, car state, bookkeeping)':46s} {rest / p_n * 1e3:8.3f} {rest / p_seconds:6.1%}")  # fmt: skip
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tracks", type=int, default=5, help="tracks in the group")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--path", nargs="+", default=["before", "now"], choices=["before", "now"])
    parser.add_argument("--out", help="also write the lines to this file")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as a run_groups worker
    with tempfile.TemporaryDirectory() as tmp:
        act = RunPolicy(make_run(Path(tmp)))()
        lines = [
            f"CPU: {machine.describe()}",
            f"one worker, {args.tracks} tracks × ≤ {args.steps} steps in lockstep, {CAMERA} "
            f"camera {SIZE} px, Model1 with speed input (torch fp32, 1 thread)",
        ]
        for path in args.path:
            lines += profile(path, held_out_seeds(args.tracks), args.steps, act)
    print("\n".join(lines))
    if args.out:
        atomic_write(args.out, lambda p: p.write_text("\n".join(lines) + "\n"))


if __name__ == "__main__":
    main()
