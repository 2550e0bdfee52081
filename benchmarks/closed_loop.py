"""Closed-loop evaluation speed: today's grouped loop against the one before it, in one run.

By default (issue 24), on the same tracks and the same driver network (Model1 with speed
input, torch fp32, one thread per worker), ``run_groups`` as evaluation and DAgger call it:

- before: the grouped loop as it was until 2026-12-20, kept callable here: PIL's hood
  rasteriser, CarRacing's tile colours one array each (re-read one by one every frame), the
  oracle asked every step although a policy driving alone never executes its action (a
  DAgger mixture of beta = 1e-12 asks it so and, in any real drive, never executes it);
- now: the default path (the compiled rasteriser, the tile colours in one array, no oracle
  where nobody reads it) — the same frames and actions;
- now with groups of 10 (the policy is cheaper per frame in a larger batch; the groups, so
  a drive's batch mates, differ from evaluation's default of 5) and now with ONNX Runtime
  fp32 (actions within float32 rounding of torch's): levers measured, not the defaults;
- Gymnasium's own ``CarRacing-v3`` stepping with its 96×96 frame drawn every step, in one
  process: the rates per worker are also given as multiples of it.

``--history`` also runs the earlier comparisons (2026-12-16), on the same tracks:

- baseline: the previous evaluation, exactly: a process pool in which every worker drives
  one track at a time and runs the driver on each single frame (batch 1), the env drawing
  its own top-down frame on every step although the hood camera never shows it;
- the same loop without that frame (what ``drive`` does since 2026-12-16);
- central lockstep: ``lockstep_central.run_drives`` (beside this script): every worker steps its share of
  the tracks, the driver runs in this process once per step on all tracks' frames;
- grouped (what evaluation and DAgger use): ``run_groups``: each worker drives groups of 5
  tracks to the end, its own driver once per step on the group's frames;
- the simulator and the camera alone (oracle actions, no network), per process;
- a worker's share of its own ceiling: one group of tracks driven in this process by the
  driver (torch fp32, and ONNX Runtime fp32 where installed), its actions recorded, then the
  same drives replayed from those actions with no network — the simulator + camera on
  exactly the drives the worker drove (an untrained driver spins off the road and sees
  more polygons than the oracle's clean lap, so the oracle's rate is no fair ceiling).

Prints steps/s of each, the ratios to the baseline (target ≥ 3×) and a grouped worker's
share of the simulator + camera rate on its own drives (issue 14's target: ≥ 70 %). The
driver's weights are untrained (a trained one costs the same per frame) unless ``--run``
names a driver run; drives that end early are counted by their real steps.

    python benchmarks/closed_loop.py [--tracks 20] [--steps 300] [--workers 2] [--run RUN]
                                     [--history]
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing as mp
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gazedrive import machine
from gazedrive.eval.closed_loop import drive, held_out_seeds
from gazedrive.io import atomic_write, write_json
from gazedrive.models.backend import BackendPolicy
from gazedrive.models.backend_build import Unavailable
from gazedrive.models.driver import Driver, DriverConfig
from gazedrive.models.io import WEIGHTS_FILE, save_model
from gazedrive.models.pipeline import Pipeline, RunPolicy
from gazedrive.models.run_info import CONFIG_FILE
from gazedrive.sim.cameras import CameraView
from gazedrive.sim.env import CarRacingSimulator, WorldOnlyCarRacing, make_env
from gazedrive.sim.gym_env import CarRacingCameraEnv
from gazedrive.sim.lockstep import DriveGroup, DriveSpec, run_groups
from gazedrive.sim.oracle import PurePursuitOracle
from gazedrive.train.config import resolve_config
from lockstep_central import run_drives  # beside this script (its folder is on sys.path)

CAMERA, SIZE = "hood", 96


def make_run(folder: Path) -> Path:
    """A driver run folder with untrained Model1-with-speed weights (seeded), its config.json
    the real TrainConfig plus the frame fields ``fit`` adds (no dataset: it was not trained)."""
    torch.manual_seed(0)
    driver = Driver(DriverConfig(speed_input=True))
    save_model(folder / WEIGHTS_FILE, driver)
    config = resolve_config("driver", str(folder / "no-dataset"), speed_input=True).to_dict()
    frames = {"frame_shape": [SIZE, SIZE, 3], "hud_rows": 0, "camera": CAMERA}
    write_json(folder / CONFIG_FILE, {"config": "TrainConfig", **config, **frames})
    return folder


class OneFrame:
    """The old per-track policy: the pipeline on one frame at a time."""

    def __init__(self, run: str) -> None:
        self.run = run

    def reset(self, sim) -> None:
        self.pipeline = Pipeline.from_run(self.run)

    def act(self, frame: np.ndarray, speed: float) -> np.ndarray:
        return self.pipeline.act(frame, speed)


def _one_track(args: tuple[str, int, int, bool]) -> int:
    run, seed, steps, top_frames = args
    torch.set_num_threads(1)
    return drive(OneFrame(run), seed, steps, CAMERA, SIZE, top_frames=top_frames).steps


def baseline(
    run: Path, seeds: list[int], steps: int, workers: int, top_frames: bool = True
) -> tuple[float, int]:
    """One track at a time, batch 1; ``top_frames``: the env also draws its top-down frame,
    as every drive did before 2026-12-16 (the old evaluation loop exactly)."""
    started = time.perf_counter()
    with mp.get_context("spawn").Pool(workers) as pool:
        jobs = [(str(run), s, steps, top_frames) for s in seeds]
        total = sum(pool.map(_one_track, jobs))
    return time.perf_counter() - started, total


def lockstep(run: Path, seeds: list[int], steps: int, workers: int) -> tuple[float, int]:
    policy = Pipeline.from_run(run).act
    specs = [DriveSpec(seed=s, max_steps=steps) for s in seeds]
    started = time.perf_counter()
    results = run_drives(specs, policy, CAMERA, SIZE, workers, progress=False)
    return time.perf_counter() - started, sum(r["steps"] for r in results)


def grouped(run: Path, seeds: list[int], steps: int, workers: int) -> tuple[float, int]:
    specs = [DriveSpec(seed=s, max_steps=steps) for s in seeds]
    started = time.perf_counter()
    results = run_groups(specs, RunPolicy(run), CAMERA, SIZE, workers, progress=False)
    return time.perf_counter() - started, sum(r["steps"] for r in results)


class TileColoursOneByOne(WorldOnlyCarRacing):
    """The world-only env as it was until 2026-12-20: each tile's colour its own array, which
    the hood renderer re-reads one by one every frame."""

    def _share_tile_colours(self) -> None:
        pass


def before_env(camera: str, frame_size: int, max_steps: int | None = None) -> CarRacingCameraEnv:
    """The camera env of the grouped loop until 2026-12-20: PIL's rasteriser (the same
    frames, drawn slower) and the tile colours one array each."""
    from gymnasium.wrappers import OrderEnforcing, TimeLimit

    env = CarRacingCameraEnv(camera, frame_size, max_steps=max_steps, raster="pil")
    old = TimeLimit(OrderEnforcing(TileColoursOneByOne()), max_episode_steps=max_steps)
    env._sim.env.close()
    env._sim.env = old  # the simulator steps this env instead: nothing else differs
    return env


def grouped_variant(
    factory, seeds: list[int], steps: int, workers: int, before: bool = False, group_size=None
) -> tuple[float, int]:
    """``run_groups`` on the seeds; ``before``: the loop as it was until 2026-12-20."""
    beta = 1e-12 if before else 0.0  # asks the oracle every step, as before; never executes it
    specs = [DriveSpec(seed=s, max_steps=steps, beta=beta) for s in seeds]
    env = before_env if before else None
    started = time.perf_counter()
    results = run_groups(
        specs, factory, CAMERA, SIZE, workers, progress=False, group_size=group_size, make_env=env
    )
    seconds = time.perf_counter() - started
    if before:
        assert sum(r["oracle_steps"] for r in results) == 0, "the oracle must not have driven"
    return seconds, sum(r["steps"] for r in results)


def gymnasium_step_rate(seed: int, steps: int) -> float:
    """Steps/s of Gymnasium's own CarRacing-v3, its 96×96 frame drawn every step."""
    env = make_env(steps + 1)
    env.reset(seed=seed)
    action = np.array([0.0, 0.3, 0.0], np.float32)
    started = time.perf_counter()
    for _ in range(steps):
        env.step(action)
    rate = steps / (time.perf_counter() - started)
    env.close()
    return rate


def simulator_alone(seed: int, steps: int, top_frames: bool = False) -> float:
    """Steps/s of CarRacing + the hood camera with the oracle driving, in this process
    (``top_frames``: the env also draws its own top-down frame, as before 2026-12-16)."""
    view = CameraView(CAMERA, SIZE)
    sim = CarRacingSimulator(steps + 1) if top_frames else view.simulator(steps + 1)
    view.frame(sim, sim.reset(seed))
    oracle = PurePursuitOracle(sim.track())
    started = time.perf_counter()
    for _ in range(steps):
        view.frame(sim, sim.step(oracle.act(sim.car_state()).action).frame)
    rate = steps / (time.perf_counter() - started)
    sim.close()
    return rate


def _drive_group(seeds: list[int], steps: int, act=None, replay=None):
    """One group driven in this process: by ``act`` (actions recorded) or by replaying the
    recorded ``replay`` actions. Returns (seconds, steps, recorded actions)."""
    from dataclasses import asdict

    from gazedrive.sim.oracle import OracleParams

    specs = [asdict(DriveSpec(seed=s, max_steps=steps)) for s in seeds]
    group = DriveGroup(specs, CAMERA, SIZE, asdict(OracleParams()), oracle_name="pursuit")
    recorded = []
    started = time.perf_counter()
    live, frames, speeds = group.observe()
    while live:
        actions = act(frames, speeds) if replay is None else replay[len(recorded)]
        recorded.append(np.asarray(actions, np.float32))
        live, frames, speeds = group.step(recorded[-1])
    seconds = time.perf_counter() - started
    group.close()
    return seconds, sum(r["steps"] for r in group.results), recorded


def worker_share(run: Path, seeds: list[int], steps: int) -> list[str]:
    """A worker's steps/s with each exact backend against the simulator + camera replaying
    the same drives' actions (one thread, one process, as a worker runs)."""
    from gazedrive.models.backend import load_backend

    torch.set_num_threads(1)
    backends = {"torch fp32": RunPolicy(run)()}  # what evaluation's workers build
    with contextlib.suppress(Unavailable):  # onnxruntime is an optional extra
        backends["ONNX Runtime fp32"] = load_backend(run, "onnx")
    lines = []
    for name, act in backends.items():
        t_policy, n, recorded = _drive_group(seeds, steps, act=act)
        t_replay, n_replay, _ = _drive_group(seeds, steps, replay=recorded)
        assert n_replay == n, "replaying the actions must drive the same steps"
        lines.append(
            f"one worker, {len(seeds)} tracks, driver on {name}: {n / t_policy:.1f} steps/s; "
            f"the same drives replayed without the driver: {n_replay / t_replay:.1f} steps/s "
            f"=> worker at {t_replay / t_policy:.0%} of the simulator + camera on its drives"
        )
    return lines


def issue24(run: Path, seeds: list[int], steps: int, workers: int) -> list[str]:
    """Today's grouped loop against the one before it, with the levers, in one run."""
    torch_policy = RunPolicy(run)
    grouped_variant(torch_policy, seeds[:workers], 5, workers)  # start the pool, warm caches
    variants = [
        ("before (until 2026-12-20): PIL raster, colours one by one, oracle asked", {"before": True}),
        ("now (the default): compiled raster, shared colours, no unread oracle", {}),
        ("now, groups of 10 (lever, not the default)", {"group_size": 10}),
    ]  # fmt: skip
    rates = {}
    for label, options in variants:
        seconds, n = grouped_variant(torch_policy, seeds, steps, workers, **options)
        rates[label] = n / seconds / workers
    with contextlib.suppress(Unavailable):
        onnx = BackendPolicy(run, backend="onnx")
        seconds, n = grouped_variant(onnx, seeds, steps, workers)
        rates["now, ONNX Runtime fp32 (lever, not the default)"] = n / seconds / workers
    gym_rate = gymnasium_step_rate(seeds[0], steps)
    before = rates[variants[0][0]]
    lines = [
        f"Gymnasium CarRacing-v3 step, 96×96 frame drawn every step (1 process): {gym_rate:.1f} steps/s"
    ]
    for label, rate in rates.items():
        lines.append(
            f"{label}: {rate:.1f} steps/s per worker = ×{rate / before:.2f} before, "
            f"×{rate / gym_rate:.1f} Gymnasium's step"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tracks", type=int, default=20)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--run", help="a trained driver run (default: untrained Model1 + speed weights)"
    )
    parser.add_argument("--history", action="store_true", help="also the comparisons of 2026-12-16")
    parser.add_argument("--out", help="also write the lines to this file")
    args = parser.parse_args()
    seeds = held_out_seeds(args.tracks)
    lines = [
        f"CPU: {machine.describe()}",
        f"{args.tracks} tracks × ≤ {args.steps} steps, {args.workers} workers, {CAMERA} camera "
        f"{SIZE} px, Model1 with speed input (fp32; torch unless said)",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(args.run) if args.run else make_run(Path(tmp))
        lines += issue24(run, seeds, args.steps, args.workers)
        if args.history:
            lines += history(run, seeds, args)
    print("\n".join(lines))
    if args.out:
        atomic_write(args.out, lambda p: p.write_text("\n".join(lines) + "\n"))


def history(run: Path, seeds: list[int], args: argparse.Namespace) -> list[str]:
    """The comparisons of 2026-12-16: the old one-track loop, the central lockstep, grouped."""
    alone_old = simulator_alone(seeds[0], args.steps, top_frames=True)
    alone = simulator_alone(seeds[0], args.steps)
    t_base, n_base = baseline(run, seeds, args.steps, args.workers)
    t_one, n_one = baseline(run, seeds, args.steps, args.workers, top_frames=False)
    t_lock, n_lock = lockstep(run, seeds, args.steps, args.workers)
    t_group, n_group = grouped(run, seeds, args.steps, args.workers)
    shares = worker_share(run, seeds[:5], args.steps)
    base_rate, lock_rate, group_rate = n_base / t_base, n_lock / t_lock, n_group / t_group
    one_rate = n_one / t_one
    return [
        "--- the comparisons of 2026-12-16 ---",
        f"simulator + camera alone (1 process): {alone:.1f} steps/s "
        f"({alone_old:.1f} with the env's own top-down frame drawn, as before)",
        f"baseline, the old loop (one track at a time, batch 1, top-down frame drawn): "
        f"{t_base:.1f} s, {base_rate:.1f} steps/s ({base_rate / args.workers:.1f} per worker)",
        f"one track at a time, batch 1, no top-down frame: {t_one:.1f} s, {one_rate:.1f} "
        f"steps/s ({one_rate / args.workers:.1f} per worker)",
        f"lockstep, batched policy:              {t_lock:.1f} s, {lock_rate:.1f} steps/s "
        f"({lock_rate / args.workers:.1f} per worker)",
        f"grouped, batched in each worker:       {t_group:.1f} s, {group_rate:.1f} steps/s "
        f"({group_rate / args.workers:.1f} per worker)",
        f"=> central lockstep / baseline: ×{lock_rate / base_rate:.2f}; grouped (what "
        f"evaluation uses) / baseline: ×{group_rate / base_rate:.2f}; a grouped worker at "
        f"{group_rate / args.workers / alone:.0%} of the simulator-alone rate (oracle drive)",
        *shares,
    ]


if __name__ == "__main__":
    main()
