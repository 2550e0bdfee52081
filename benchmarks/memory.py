"""Peak memory and speed of training from the on-disk row cache against today's in-memory path.

    python benchmarks/memory.py                     # 1× = the paper's 28,000 frames; 10×
    python benchmarks/memory.py --scale 2 --frames 4000 --batches 6   # a quick run

The data: one real episode recorded with the real simulator, given synthetic gaze, synced
and turned into saliency maps by the real stages, then repeated as many episodes as the
sizes need (hard links of its frames and maps files, a data table per episode written with
the episode's own index): content does not matter for memory, the number of frames does,
and every episode is decompressed, HUD-masked and resized on its own as a real one is.

Measured, each in a child process of its own (peak RSS = the child's VmHWM, loading
included), for RoadSal (batch 300, corner crops on) and a driver (Model1, batch 64):
  - today's in-memory path on the 1× dataset, ``--batches`` training steps;
  - the disk path (a --memory-budget-gb below the data) on the ``--scale``× dataset, the
    row cache built in the same child, then the same steps;
  - speed: both paths on the 1× dataset in one child, their steps interleaved (A B B A ...)
    so that a change in the load of this shared machine hits both; median step time.
Targets: peak ≤ 3 GB at the scaled size; disk-path speed within 10 % of in-memory.
The datasets (and their caches) live under a temporary folder deleted at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PAPER_FRAMES = 28_000
EPISODE = 1000  # frames per episode (CarRacing's 1000-step episodes)
TASKS = {"roadsal": 300, "driver": 64}  # the default batch of each
ON_DISK = 1e-9  # GB: every dataset is above it


def base_episode(work: Path) -> tuple[Path, str]:
    """One real episode with synthetic gaze and its saliency maps; its folder, maps hash."""
    from gazedrive.gaze.maps.saliency import SaliencyConfig, salmaps_dataset
    from gazedrive.gaze.sync.dataset import SyncConfig, sync_dataset
    from gazedrive.gaze.synth.config import SynthGazeConfig
    from gazedrive.gaze.synth.episodes import synth_dataset
    from gazedrive.sim.collect import CollectConfig, collect

    root = work / "base"
    collect(CollectConfig(episodes=1, max_steps=EPISODE), root, progress=False)
    synth_dataset(root, SynthGazeConfig(), progress=False)
    sync_dataset(root, SyncConfig(), progress=False)
    maps = salmaps_dataset(root, SaliencyConfig(), progress=False)
    return root, maps.name


def repeated_dataset(base: Path, maps_hash: str, target: Path, frames: int) -> int:
    """``target``: the base episode as ⌈frames / length⌉ episodes (the last one the test
    split); the number of training frames."""
    import pyarrow.parquet as pq

    from gazedrive import constants
    from gazedrive.data.folders import episode_name
    from gazedrive.data.reader import DatasetReader
    from gazedrive.data.writer import rebuild_index

    reader = DatasetReader(base)
    src = reader.episode_indices()[0]
    length = len(reader.load_table(src))
    table = pq.read_table(base / constants.DATA_DIR / f"{episode_name(src)}.parquet")
    meta = json.loads(table.schema.metadata[constants.PARQUET_META_KEY])
    n = -(-frames // length) + 1
    sal_src = base / constants.SALMAPS_DIR / maps_hash
    sal_dst = target / constants.SALMAPS_DIR / maps_hash
    for sub in (constants.META_DIR, constants.DATA_DIR, constants.FRAMES_DIR):
        (target / sub).mkdir(parents=True, exist_ok=True)
    sal_dst.mkdir(parents=True, exist_ok=True)
    shutil.copy2(base / constants.META_DIR / constants.INFO_FILE, target / constants.META_DIR)
    shutil.copy2(sal_src / "config.json", sal_dst)
    for i in range(n):
        name = episode_name(i)
        os.link(
            base / constants.FRAMES_DIR / f"{episode_name(src)}.npz",
            target / "frames" / f"{name}.npz",
        )
        os.link(sal_src / f"{episode_name(src)}.npz", sal_dst / f"{name}.npz")
        split = constants.SPLIT_TEST if i == n - 1 else constants.SPLIT_TRAIN
        episode_meta = {**meta, constants.EPISODE_INDEX: i, "split": split}
        own = table.replace_schema_metadata({constants.PARQUET_META_KEY: json.dumps(episode_meta)})
        pq.write_table(own, target / constants.DATA_DIR / f"{name}.parquet")
    rebuild_index(target)
    return (n - 1) * length


# --- children ------------------------------------------------------------------------------


def _trainer(task: str, data: str, budget: float | None):
    import torch

    from gazedrive.train.config import resolve_config
    from gazedrive.train.loop import Trainer
    from gazedrive.train.tasks import make_task

    config = resolve_config(
        task, data, batch_size=TASKS[task], memory_budget_gb=budget, precision="fp32"
    )
    torch.set_num_threads(config.threads)
    return Trainer(config, make_task(config))


def _batches(trainer, count: int):
    from gazedrive.data import datasets

    n = datasets.data_size(trainer.task.fit_data)
    order = datasets.epoch_order(n, 1, trainer.config.seed)
    return datasets.batch_indices(order, trainer.config.batch_size)[:count]


def _peak_rss() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def child_peak(task: str, data: str, budget: float | None, count: int) -> dict:
    started = time.perf_counter()
    trainer = _trainer(task, data, budget)
    loaded = time.perf_counter() - started
    for indices in _batches(trainer, count):
        trainer.train_step(indices)
    return {
        "peak_rss": _peak_rss(),
        "load_s": round(loaded, 1),
        "storage": trainer.task.data_loading["storage"],
        "fit_samples": len(trainer.task.fit_data["frames"]),
    }


def child_speed(task: str, data: str, count: int) -> dict:
    """Both paths in one process, their steps interleaved; median seconds per step."""
    memory, disk = _trainer(task, data, None), _trainer(task, data, ON_DISK)
    assert memory.task.data_loading["storage"] == "memory"
    assert disk.task.data_loading["storage"] == "disk"
    times: dict[str, list[float]] = {"memory": [], "disk": []}
    paths = [("memory", memory), ("disk", disk)]
    for step, indices in enumerate(_batches(memory, count + 1)):
        for name, trainer in paths if step % 2 else paths[::-1]:  # A B B A: neither always first
            start = time.perf_counter()
            trainer.train_step(indices)
            if step:  # the first step warms up both
                times[name].append(time.perf_counter() - start)
    batch = memory.config.batch_size
    return {name: batch / statistics.median(t) for name, t in times.items()}


def _run_child(*args: str) -> dict:
    proc = subprocess.run(
        [sys.executable, __file__, "--child", *args], capture_output=True, text=True
    )
    if proc.returncode:
        raise RuntimeError(f"child {args} failed:\n{proc.stdout}\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _cache_bytes(root: Path) -> int:
    return sum(f.stat().st_size for f in root.rglob("*.bin"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=PAPER_FRAMES, help="frames of the 1× set")
    parser.add_argument("--scale", type=float, default=10.0, help="the large set, × --frames")
    parser.add_argument("--batches", type=int, default=20, help="training steps per measure")
    parser.add_argument("--work", default=None, help="folder for the datasets (default: a temp)")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, task, data, *rest = args.child
        if kind == "peak":
            budget = None if rest[0] == "memory" else ON_DISK
            out = child_peak(task, data, budget, int(rest[1]))
        else:
            out = child_speed(task, data, int(rest[0]))
        print(json.dumps(out))
        return

    from gazedrive import machine

    work = Path(tempfile.mkdtemp(prefix="gazedrive-memory-", dir=args.work))
    try:
        started = time.perf_counter()
        base, maps_hash = base_episode(work)
        small = repeated_dataset(base, maps_hash, work / "x1", args.frames)
        large = repeated_dataset(base, maps_hash, work / "xN", round(args.scale * args.frames))
        print(f"machine: {machine.describe()}")
        print(
            f"datasets: 1× {small:,} training frames, {args.scale:g}× {large:,} "
            f"(built in {time.perf_counter() - started:.0f} s); {args.batches} steps a measure"
        )
        for task, batch in TASKS.items():
            mem = _run_child("peak", task, str(work / "x1"), "memory", str(args.batches))
            before = _cache_bytes(work / "xN")
            disk = _run_child("peak", task, str(work / "xN"), "disk", str(args.batches))
            cache = _cache_bytes(work / "xN") - before
            speed = _run_child("speed", task, str(work / "x1"), str(args.batches))
            print(
                f"{task} (batch {batch}): peak RSS in memory 1× {mem['peak_rss'] / 1e9:.2f} GB "
                f"({mem['fit_samples']:,} fit samples, loaded in {mem['load_s']} s); on disk "
                f"{args.scale:g}× {disk['peak_rss'] / 1e9:.2f} GB ({disk['fit_samples']:,} "
                f"fit samples, cache {cache / 1e9:.1f} GB built in {disk['load_s']} s); "
                f"ratio {disk['peak_rss'] / mem['peak_rss']:.2f}"
                f" [target ≤ 3 GB: {'met' if disk['peak_rss'] <= 3e9 else 'MISSED'}]"
            )
            ratio = speed["disk"] / speed["memory"]
            print(
                f"{task}: speed on 1×, interleaved: in memory {speed['memory']:.0f} img/s, "
                f"on disk {speed['disk']:.0f} img/s; ratio {ratio:.3f}"
                f" [target ≥ 0.90: {'met' if ratio >= 0.9 else 'MISSED'}]"
            )
            sys.stdout.flush()
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
