"""Training speed of gazedrive's loop against a plain eager fp32 loop, measured in one run.

    python benchmarks/train.py                       # speed on synthetic frames
    python benchmarks/train.py --data DS --check-epochs 3 --out notes.txt
                                                     # + fp32 vs bf16 validation loss on DS

Speed: images per second of training steps (forward, backward, update) at the paper's
RoadSal batch (300) and the driver batch (64), for
  - plain:   eager fp32, NCHW, torch.optim.SGD / Adam, float batches made per step;
  - gazedrive variants: the real Trainer.train_step (uint8 batches indexed from memory and
    normalised on the fly) with channels_last, and with bf16 compute + fp32 master weights.
Steps of the variants are interleaved (A B C A B C ...) so a change in machine load hits
all of them alike; the median step time is reported.

Work and peak: the FLOPs of one training step per image (forward and backward, counted by
``torch.utils.flop_counter`` on the plain loop: the same model), and the default variant's
GFLOP/s as a share of an estimated fp32 peak of the cores used: threads × clock (the
``cpu MHz`` of /proc/cpuinfo, the clock at the time, not the turbo ceiling) × FLOPs per
cycle from the CPU flags (two FMA pipes: 64 with AVX-512, 32 with AVX2 + FMA). bf16/AMX
peaks are higher; the share is stated against fp32.

Precision check (--data): the same seed and data trained in fp32 and in bf16 (fp32 master
weights), validation loss compared epoch by epoch with the fp32 weights. This decides
which tasks `--precision auto` runs in bf16 (gazedrive.train.defaults.BF16_AUTO_TASKS).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from gazedrive.models.driver import Driver
from gazedrive.models.roadsal import RoadSal
from gazedrive.train.config import resolve_config
from gazedrive.train.loop import Trainer, fit
from gazedrive.train.precision import bf16_supported
from gazedrive.train.tasks import DriverTask, RoadSalTask


def synthetic(task: str, n: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    frames = torch.randint(0, 256, (n, 96, 96, 3), dtype=torch.uint8, generator=g)
    frames[:, -12:] = 0
    if task == "roadsal":
        return {"frames": frames, "targets": torch.rand(n, 48, 48, generator=g)}
    return {
        "frames": frames,
        "actions": torch.rand(n, 3, generator=g),
        "speed": torch.rand(n, generator=g) * 100,  # recorded per frame; unused by Model1
    }


class SyntheticRoadSal(RoadSalTask):
    def __init__(self, n: int) -> None:  # no dataset: random frames, the real per_sample
        self.fit_data = self.val_data = synthetic("roadsal", n)
        self.module = self.saved = RoadSal()
        self.resolved, self.episodes = {}, {}


class SyntheticDriver(DriverTask):
    def __init__(self, n: int) -> None:
        self.fit_data = self.val_data = synthetic("driver", n)
        self.kind, self.attention, self.floor = "raw", None, 0.0
        self.fusion, self.history = "multiply", 1  # the paper's Model1: one frame, no fusion
        self.module = self.saved = Driver()
        self.resolved, self.episodes = {}, {}


class PlainLoop:
    """The baseline: what a straightforward PyTorch training loop does."""

    def __init__(self, task: str, data: dict[str, torch.Tensor]) -> None:
        torch.manual_seed(0)
        self.task, self.data = task, data
        self.model = RoadSal() if task == "roadsal" else Driver()
        params = self.model.parameters()
        self.opt = (
            torch.optim.SGD(params, lr=1e-3, momentum=0.9)
            if task == "roadsal"
            else torch.optim.Adam(params, lr=1e-3)
        )

    def train_step(self, idx: torch.Tensor) -> float:
        x = self.data["frames"][idx].permute(0, 3, 1, 2).contiguous().float() / 255.0
        out = self.model(x)
        if self.task == "roadsal":
            t = self.data["targets"][idx]
            loss = -F.cosine_similarity(out.flatten(1), t.flatten(1), dim=1).mean()
        else:
            loss = F.mse_loss(out, self.data["actions"][idx])
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return float(loss.detach())


def project_trainer(task: str, n: int, precision: str, channels_last: bool) -> Trainer:
    config = resolve_config(task, "synthetic", precision=precision, channels_last=channels_last)
    t = SyntheticRoadSal(n) if task == "roadsal" else SyntheticDriver(n)
    return Trainer(config, t)


def speed(task: str, batch: int, steps: int) -> list[tuple[str, float]]:
    n = batch * 4
    variants = {
        "plain eager fp32 (NCHW)": PlainLoop(task, synthetic(task, n)),
        "gazedrive fp32 channels_last": project_trainer(task, n, "fp32", True),
    }
    if bf16_supported():
        variants["gazedrive bf16 + fp32 master"] = project_trainer(task, n, "bf16", True)
    auto = resolve_config(task, "x", precision="auto").precision
    times: dict[str, list[float]] = {k: [] for k in variants}
    for step in range(steps + 2):
        idx = torch.randperm(n, generator=torch.Generator().manual_seed(step))[:batch]
        for name, loop in variants.items():
            started = time.perf_counter()
            loop.train_step(idx)
            if step >= 2:  # the first steps create oneDNN primitives
                times[name].append(time.perf_counter() - started)
    rates = [(name, batch / statistics.median(t)) for name, t in times.items()]
    default = "gazedrive bf16 + fp32 master" if auto == "bf16" else "gazedrive fp32 channels_last"
    return [*rates, (f"=> gazedrive default (--precision auto = {auto})", dict(rates)[default])]


def flops_per_image(task: str, batch: int = 8) -> float:
    """FLOPs of one training step (forward + backward) per image, counted on the plain loop."""
    from torch.utils.flop_counter import FlopCounterMode

    loop = PlainLoop(task, synthetic(task, batch))
    with FlopCounterMode(display=False) as counter:
        loop.train_step(torch.arange(batch))
    return counter.get_total_flops() / batch


def fp32_peak_gflops(threads: int) -> tuple[float, str]:
    """An estimate of the fp32 peak of ``threads`` cores, and how it was estimated."""
    try:
        info = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return float("nan"), "no /proc/cpuinfo"
    flags = next((line for line in info if line.startswith("flags")), "").split()
    mhz = next((float(line.split(":")[1]) for line in info if line.startswith("cpu MHz")), 0.0)
    per_cycle = 64 if "avx512f" in flags else 32 if {"avx2", "fma"} <= set(flags) else 8
    peak = threads * mhz / 1000 * per_cycle
    return peak, f"{threads} cores × {mhz / 1000:.2f} GHz × {per_cycle} fp32 FLOPs/cycle"


def precision_check(
    task: str, data: str, epochs: int, batch: int | None, lr: float | None
) -> list[str]:
    lines, curves = [], {}
    for precision in ("fp32", "bf16"):
        with tempfile.TemporaryDirectory() as tmp:
            config = resolve_config(
                task, data, epochs=epochs, precision=precision, batch_size=batch, lr=lr
            )
            started = time.perf_counter()
            rows = fit(config, Path(tmp) / "run", progress=False)
            curves[precision] = ([r["val_loss"] for r in rows], time.perf_counter() - started)
    for precision, (curve, seconds) in curves.items():
        lines.append(
            f"  {task} {precision}: val_loss by epoch {' '.join(f'{v:.4f}' for v in curve)}"
            f"  ({seconds:.0f} s)"
        )
    a, b = curves["fp32"][0][-1], curves["bf16"][0][-1]
    lines.append(f"  {task}: final val_loss bf16 − fp32 = {b - a:+.4f} ({(b - a) / abs(a):+.1%})")
    return lines


def cpu_summary() -> list[str]:
    try:
        info = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        info = []
    flags = next((line for line in info if line.startswith("flags")), "")
    model = next(
        (line.split(":", 1)[1].strip() for line in info if line.startswith("model name")),
        platform.processor(),
    )
    return [
        f"cpu: {model}; torch {torch.__version__}; threads {torch.get_num_threads()}; "
        f"capability {torch.backends.cpu.get_cpu_capability()}",
        f"oneDNN bf16 supported: {bf16_supported()}; AVX512-BF16: {'avx512_bf16' in flags}; "
        f"AMX: {'amx_bf16' in flags}",
    ]


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--steps", type=int, default=6, help="measured steps per variant (default 6)")
    ap.add_argument("--data", help="dataset with salmaps for the fp32 vs bf16 validation check")
    ap.add_argument("--check-epochs", type=int, default=3)
    ap.add_argument(
        "--check-batch", type=int, help="batch size of the precision check (task default)"
    )
    ap.add_argument(
        "--check-lr", type=float, help="RoadSal learning rate of the check (paper 1e-3)"
    )
    ap.add_argument("--threads", type=int, help="torch threads (default: all cores)")
    ap.add_argument("--out", help="also write the report to this file")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    lines = [
        "# gazedrive training benchmark",
        f"command: {' '.join(sys.argv)}",
        *cpu_summary(),
        f"load average at start (other processes share these cores): {os.getloadavg()[0]:.2f}",
        "",
    ]
    print("\n".join(lines), flush=True)
    for task, batch in (("roadsal", 300), ("driver", 64)):
        rates = speed(task, batch, args.steps)
        base = rates[0][1]
        block = [f"{task} training, batch {batch}, median of {args.steps} steps:"]
        block += [f"  {name:48s} {rate:8.1f} images/s   ×{rate / base:.2f}" for name, rate in rates]
        flops = flops_per_image(task)
        peak, how = fp32_peak_gflops(torch.get_num_threads())
        achieved = flops * rates[-1][1] / 1e9
        block.append(
            f"  work: {flops / 1e6:.0f} MFLOP per image per training step; the default "
            f"reaches {achieved:.1f} GFLOP/s = {achieved / peak:.0%} of an estimated fp32 peak "
            f"of {peak:.0f} GFLOP/s ({how})"
        )
        print("\n".join(block), flush=True)
        lines += [*block, ""]
    if args.data:
        block = [f"precision check on {args.data} ({args.check_epochs} epochs, same seed):"]
        for task in ("roadsal", "driver"):
            block += precision_check(
                task,
                args.data,
                args.check_epochs,
                args.check_batch,
                args.check_lr if task == "roadsal" else None,
            )
        print("\n".join(block), flush=True)
        lines += block
    lines.append(f"load average at end: {os.getloadavg()[0]:.2f}")
    print(lines[-1])
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
