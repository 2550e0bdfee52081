"""Frame → action latency of the Model1/2/3 pipelines on every inference backend, one
thread, and the backend gazedrive chooses (gazedrive.models.backend).

    python benchmarks/infer.py                                   # freshly initialised weights
    python benchmarks/infer.py --model1 R1 --model2 R2 --model3 R3 --out notes.txt

For each pipeline (raw uint8 frame with HUD → HUD mask → attention → multiply → driver →
clipped action) it times, with torch.set_num_threads(1) and one-thread ONNX Runtime
sessions, at batch 1 (``drive --model``) and batch 5 (a closed-loop lockstep group):
  - torch fp32:   Pipeline.act, the reference;
  - torch int8:   fast_pipeline, static int8 convolutions calibrated on training frames,
                  frozen into TorchScript (one-frame drivers without the speed only);
  - onnx fp32:    the graph `gazedrive export` writes, in ONNX Runtime;
  - onnx int8:    that graph quantized statically (QDQ) by onnxruntime.quantization.
Each backend's largest action difference to torch fp32 on the compared frames is printed,
and the choice of gazedrive.models.backend.pick from these very timings: for ``drive
--model`` the fastest within APPROX_TOLERANCE, for closed loop the fastest within
EVAL_TOLERANCE and never int8. Backends are interleaved in rounds so machine load affects
all alike; medians are reported. Latency does not depend on the weights' values, so
untrained pipelines time the same as trained ones (their int8 differences do not).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from gazedrive.machine import describe
from gazedrive.models import backend as backends
from gazedrive.models.autotasksal import Net1
from gazedrive.models.driver import Driver
from gazedrive.models.pipeline import Pipeline
from gazedrive.models.roadsal import RoadSal

NAMES = {"model1": "raw", "model2": "roadsal", "model3": "autotasksal"}
LABELS = {
    "torch": "torch fp32",
    "int8": "torch int8 (fast_pipeline)",
    "onnx": "onnxruntime fp32",
    "onnx_int8": "onnxruntime int8 (static QDQ)",
}


def build(name: str, run: str | None) -> Pipeline:
    if run:
        return Pipeline.from_run(run)
    torch.manual_seed(0)
    kind = NAMES[name]
    attention = {"raw": None, "roadsal": RoadSal(), "autotasksal": Net1()}[kind]
    return Pipeline(Driver(), kind, attention)


def dataset_frames(root: str, pipeline: Pipeline):
    """Compare on the test episodes, calibrate on the training ones (as for a run)."""
    from gazedrive.data.reader import DatasetReader

    reader = DatasetReader(root)
    tests, train = reader.episode_indices("test"), reader.episode_indices("train")
    frames, speeds = backends.episode_frames(reader, tests, pipeline, backends.SAMPLES)
    calibration, cal_speeds = backends.episode_frames(reader, train[:1], pipeline, backends.SAMPLES)
    test_frames = np.concatenate([reader.load_frames(e) for e in tests])
    test_actions = np.concatenate([reader.load_episode(e).actions for e in tests])
    return (frames, speeds, calibration, cal_speeds, f"test episodes of {root}"), (
        test_frames,
        test_actions,
    )


def chosen_line(choice: backends.BackendChoice, use: str) -> str:
    fastest = min(choice.ms, key=lambda b: choice.ms[b][choice.batch])
    why = (
        "fastest measured"
        if fastest == choice.backend
        else f"fastest within {choice.tolerance:.0e} of torch fp32"
        + (", no int8" if choice.purpose == "closed_loop" else "")
        + f"; {fastest} was faster but its |Δaction| is {choice.max_diff[fastest]:.1e}"
    )
    return f"  => chosen: {choice.backend} ({why}) for {use}, batch {choice.batch}"


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    for name in NAMES:
        ap.add_argument(f"--{name}", help=f"{name} run folder (default: untrained weights)")
    ap.add_argument(
        "--frames",
        help="dataset folder: calibrate int8 on its first training episode, compare on its "
        "test episodes and print the action MSE of fp32 and int8 there (default: the run's "
        "dataset for a run, random frames for untrained weights)",
    )
    ap.add_argument(
        "--repeats", type=int, default=200, help="timed calls per backend and batch (default 200)"
    )
    ap.add_argument("--out", help="also write the report to this file")
    args = ap.parse_args()
    import onnxruntime as ort

    torch.set_num_threads(1)
    lines = [
        "# gazedrive inference benchmark (one thread; batch 1 = drive --model, "
        f"batch {backends.CLOSED_LOOP_BATCH} = a closed-loop group)",
        f"command: {' '.join(sys.argv)}",
        f"CPU: {describe()}",
        f"torch {torch.__version__}, onnxruntime {ort.__version__}, "
        f"capability {torch.backends.cpu.get_cpu_capability()}",
        f"load average at start (other processes share these cores): {os.getloadavg()[0]:.2f}",
        f"tolerances: closed loop {backends.EVAL_TOLERANCE:.0e} (no int8), drive --model "
        f"{backends.APPROX_TOLERANCE:.0e} (max |Δaction| to torch fp32)",
        "",
    ]
    print("\n".join(lines), flush=True)
    rounds = 10
    with tempfile.TemporaryDirectory() as tmp:
        for name in NAMES:
            run = getattr(args, name)
            pipeline = build(name, run)
            scored = None
            if args.frames:
                sample, scored = dataset_frames(args.frames, pipeline)
            else:
                sample = backends.sample_frames(run, pipeline)
            frames, speeds, calibration, cal_speeds, source = sample
            entry = backends.measure(
                pipeline,
                frames,
                speeds,
                calibration,
                cal_speeds,
                Path(tmp),
                name,
                rounds=rounds,
                calls=max(1, args.repeats // rounds),
            )
            entry["frames"] = source
            block = [f"{name} ({pipeline.kind}); |Δaction| on {source}:"]
            for b in backends.BACKENDS:
                if b not in entry["ms"]:
                    block.append(f"  {LABELS[b]:30s} not offered: {entry['unavailable'][b]}")
                    continue
                ms = entry["ms"][b]
                times = "   ".join(f"batch {n} {t:7.3f} ms" for n, t in ms.items())
                block.append(f"  {LABELS[b]:30s} {times}   max |Δ| {entry['max_diff'][b]:.1e}")
            for purpose, use in (("interactive", "drive --model"), ("closed_loop", "closed loop")):
                block.append(chosen_line(backends.pick(entry, purpose), use))
            if scored is not None and "int8" in entry["ms"]:
                test_frames, test_actions = scored
                fast = backends.build("int8", pipeline, Path(tmp), calibration, cal_speeds, name)
                fp32_mse = float(((pipeline.act(test_frames) - test_actions) ** 2).mean())
                int8_mse = float(((fast(test_frames) - test_actions) ** 2).mean())
                block.append(
                    f"  action MSE on the {len(test_frames)} test frames: fp32 {fp32_mse:.5f}, "
                    f"int8 {int8_mse:.5f} ({100 * (int8_mse / fp32_mse - 1):+.2f} %)"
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
