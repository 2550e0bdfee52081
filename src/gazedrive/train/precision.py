"""Training precision: fp32 or bf16, chosen by measurement on the CPU a run trains on.

``--precision auto`` trains a task in bf16 (with fp32 master weights) only where all three
hold: the CPU computes bf16 natively (AVX512-BF16 or AMX: elsewhere oneDNN emulates it, and
it was measured slower than fp32), bf16 is validated for the task (its validation loss
matched fp32's: :data:`gazedrive.train.defaults.BF16_AUTO_TASKS`), and bf16 training steps
are measured faster than fp32 channels_last ones on this machine by :data:`MARGIN` at least.
A rule from CPU flags alone was wrong both ways on CPUs met so far (bf16 ×0.87 against fp32
×1.63 on one, ×1.93 against ×1.32 on another), so the speeds are timed, once per machine
and task: the real model's training step (uint8 frames → forward → backward → update) at
the task's batch size on synthetic frames, both precisions interleaved so a change in load
hits both alike. The timings are cached in ``precision.json`` under the user's cache folder
(``$GAZEDRIVE_CACHE_DIR``, else ``$XDG_CACHE_HOME/gazedrive`` or ``~/.cache/gazedrive``),
keyed by the CPU, its features and the library versions, so every later run on the machine
decides the same way without timing again; each run's ``config.json`` records what decided.
"""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import time
from pathlib import Path
from typing import Any

import torch

from gazedrive import __version__
from gazedrive.io import write_json
from gazedrive.machine import cpu_features, cpu_name, native_bf16, usable_cores
from gazedrive.train.defaults import BF16_AUTO_TASKS, PRECISIONS
from gazedrive.train.schedules import ComputeCopy

MARGIN = 1.1  # bf16 must train this much faster: a near tie would flip with the load
CACHE_NAME = "precision.json"
FORMAT = 1


def bf16_supported(device: str = "cpu") -> bool:
    """bf16 that is computed, not emulated: oneDNN reports bf16 support on any AVX-512 CPU
    (it emulates it there, and RoadSal then trained no faster than fp32), so on the CPU it
    also takes AVX512-BF16 or AMX in the CPU flags."""
    if device == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return bool(
        torch.backends.mkldnn.is_available()
        and torch.ops.mkldnn._is_mkldnn_bf16_supported()
        and native_bf16()
    )


def cache_dir() -> Path:
    if os.environ.get("GAZEDRIVE_CACHE_DIR"):
        return Path(os.environ["GAZEDRIVE_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "gazedrive"


def machine_key(threads: int | None = None) -> str:
    """What a timing holds for: this CPU, its features, torch's and gazedrive's versions,
    and the threads the step runs on (``threads``: the ones the run will train with; by
    default the process's present count)."""
    features = ",".join(sorted(f for f, on in cpu_features().items() if on))
    return (
        f"{cpu_name()} [{features}] torch {torch.__version__} gazedrive {__version__} "
        f"threads {timed_threads(threads)}"
    )


def timed_threads(threads: int | None) -> int:
    """The thread count a timing runs on and is cached under: the run's, but no more than
    the cores this process may use (more threads only share them, and are timed as them)."""
    return min(threads or torch.get_num_threads(), usable_cores())


@contextlib.contextmanager
def _torch_threads(threads: int | None):
    """torch's intra-op threads set to ``threads`` for the block (None: left as they are)."""
    before = torch.get_num_threads()
    if threads:
        torch.set_num_threads(timed_threads(threads))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _model(task: str) -> torch.nn.Module:
    """The network a task trains, at its default architecture (the one timed)."""
    if task == "roadsal":
        from gazedrive.models.roadsal import RoadSal

        return RoadSal()
    if task == "salfcn":
        from gazedrive.models.salfcn import SalFCN

        return SalFCN()
    if task == "autotasksal":
        from gazedrive.models.autotasksal import Net1

        return Net1()
    from gazedrive.models.driver import Driver

    return Driver()


TIMED_BATCH = 64  # the drivers' batch; RoadSal's 300 gives the same ratio at 5× the wait


def time_training_steps(
    task: str, batch: int = TIMED_BATCH, steps: int = 3, threads: int | None = None
) -> dict[str, Any]:
    """Images per second of the task's training step in fp32 (channels_last) and bf16 (fp32
    master weights), median of ``steps`` after two warm-up steps, interleaved, on
    ``threads`` threads (None: the process's)."""
    with _torch_threads(threads):
        return _time_training_steps(task, batch, steps)


def _time_training_steps(task: str, batch: int, steps: int) -> dict[str, Any]:
    generator = torch.Generator().manual_seed(0)
    frames = torch.randint(0, 256, (batch, 96, 96, 3), dtype=torch.uint8, generator=generator)
    variants = {}
    for precision in ("fp32", "bf16"):
        torch.manual_seed(0)
        master = _model(task).to(memory_format=torch.channels_last)
        dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        compute = ComputeCopy(master, dtype)
        optimizer = torch.optim.SGD(master.parameters(), lr=1e-4, momentum=0.9)
        variants[precision] = (compute, optimizer, dtype)
    times: dict[str, list[float]] = {name: [] for name in variants}
    for step in range(steps + 2):
        for name, (compute, optimizer, dtype) in variants.items():
            started = time.perf_counter()
            compute.zero_grad()
            x = (
                frames.permute(0, 3, 1, 2)
                .to(dtype)
                .div(255)
                .contiguous(memory_format=torch.channels_last)
            )
            out = compute.model.train()(x)
            out.float().square().mean().backward()  # the loss's cost is negligible here
            compute.grads_to_master()
            optimizer.step()
            compute.refresh()
            if step >= 2:  # the first steps create oneDNN's primitives
                times[name].append(time.perf_counter() - started)
    rates = {name: batch / statistics.median(t) for name, t in times.items()}
    return {
        "images_per_s": {k: round(v, 1) for k, v in rates.items()},
        "batch": batch,
        "steps": steps,
        "measured": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def _read_cache() -> dict[str, Any]:
    """The cache file's timings; an empty one where it is missing, damaged or of another
    format (it only ever saves a measurement, so starting afresh loses nothing)."""
    try:
        cache = json.loads((cache_dir() / CACHE_NAME).read_text())
    except (OSError, ValueError):
        cache = None
    if not isinstance(cache, dict) or cache.get("format") != FORMAT:
        return {"format": FORMAT, "machines": {}}
    if not isinstance(cache.get("machines"), dict):
        cache["machines"] = {}
    return cache


def cached_speeds(task: str, threads: int | None = None) -> dict[str, Any] | None:
    """This machine's cached timing of ``task`` on ``threads``, or None (nothing is measured
    here)."""
    entry = _read_cache()["machines"].get(machine_key(threads), {}).get(task)
    ok = isinstance(entry, dict) and isinstance(entry.get("images_per_s"), dict)
    return entry if ok and {"fp32", "bf16"} <= set(entry["images_per_s"]) else None


def measured_speeds(task: str, threads: int | None = None) -> dict[str, Any]:
    """This machine's timing of ``task`` on ``threads`` (:func:`time_training_steps`), from
    the cache or measured now and cached."""
    entry = cached_speeds(task, threads)
    if entry is not None:
        return {**entry, "cached": True}
    cache = _read_cache()
    path = cache_dir() / CACHE_NAME
    key = machine_key(threads)
    entry = time_training_steps(task, threads=threads)
    cache["machines"].setdefault(key, {})[task] = entry
    with contextlib.suppress(OSError):  # a read-only home: chosen all the same, not remembered
        write_json(path, cache)
    return {**entry, "cached": False}


def precision_decision(
    task: str, precision: str, device: str = "cpu", threads: int | None = None
) -> dict[str, Any]:
    """The precision a run of ``task`` on ``threads`` threads trains in, and what decided it
    (for config.json). Timed on the threads the run trains with, so that the choice does
    not hang on whatever count the deciding process happens to have (a training before it
    in the same process sets its own)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision != "auto":
        return {"asked": precision, "precision": precision, "why": "asked for"}
    if not bf16_supported(device):
        return {"asked": "auto", "precision": "fp32", "why": "bf16 is not native on this CPU"}
    if task not in BF16_AUTO_TASKS:
        return {
            "asked": "auto",
            "precision": "fp32",
            "why": f"bf16 is not validated for {task} (validated: {', '.join(BF16_AUTO_TASKS)})",
        }
    if device == "cuda":
        return {"asked": "auto", "precision": "bf16", "why": "native bf16 on the GPU, validated"}
    speeds = measured_speeds(task, threads)
    rates = speeds["images_per_s"]
    faster = rates["bf16"] >= MARGIN * rates["fp32"]
    return {
        "asked": "auto",
        "precision": "bf16" if faster else "fp32",
        "why": (
            f"validated for {task}; measured on this machine "
            f"({'cached' if speeds['cached'] else 'now'}): bf16 {rates['bf16']:.1f} and fp32 "
            f"{rates['fp32']:.1f} images/s, ×{rates['bf16'] / rates['fp32']:.2f} "
            f"({'at least' if faster else 'under'} the ×{MARGIN:g} bf16 needs)"
        ),
        "measured": speeds,
    }


def resolve_precision(
    task: str, precision: str, device: str = "cpu", threads: int | None = None
) -> str:
    return precision_decision(task, precision, device, threads)["precision"]


def precision_record(task: str, device: str = "cpu", threads: int | None = None) -> dict[str, Any]:
    """For a run's config.json: what ``--precision auto`` would weigh for ``task`` here."""
    return {
        "rule": f"auto = bf16 only where bf16 is native, validated for the task and measured "
        f"≥ {MARGIN:g}× faster than fp32 on this machine",
        "native_bf16": bf16_supported(device),
        "validated": task in BF16_AUTO_TASKS,
        "measured": cached_speeds(task, threads),
        "cache": str(cache_dir() / CACHE_NAME),
    }
