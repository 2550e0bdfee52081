"""Batch-1 frame → action latency of the Model1/2/3 pipelines on one thread.

    python benchmarks/infer.py                                   # freshly initialised weights
    python benchmarks/infer.py --model1 R1 --model2 R2 --model3 R3 --out notes.txt

For each pipeline (raw uint8 frame with HUD → HUD mask → attention → multiply → driver →
clipped action) it times, with torch.set_num_threads(1) and a one-thread ONNX Runtime
session:
  - torch fp32:       Pipeline.act, the reference;
  - torch int8:       fast_pipeline, every convolution and RoadSal's FC as static int8
                      calibrated on frames of a training episode, frozen into TorchScript —
                      not bit-equal: its largest and mean action difference to fp32 on the
                      timed frames, and with --frames the action MSE of both on the test
                      episodes, are printed;
  - onnxruntime fp32: the graph `gazedrive export` writes, and its max difference to torch.
Variants are interleaved in rounds so machine load affects all alike; median and 90th
percentile of the per-frame times are reported. Latency does not depend on the weights'
values, so untrained pipelines time the same as trained ones.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gazedrive.models.autotasksal import Net1
from gazedrive.models.driver import Driver
from gazedrive.models.export import export_onnx
from gazedrive.models.fast import fast_pipeline
from gazedrive.models.pipeline import Pipeline
from gazedrive.models.roadsal import RoadSal

NAMES = {"model1": "raw", "model2": "roadsal", "model3": "autotasksal"}


def build(name: str, run: str | None) -> Pipeline:
    if run:
        return Pipeline.from_run(run)
    torch.manual_seed(0)
    kind = NAMES[name]
    attention = {"raw": None, "roadsal": RoadSal(), "autotasksal": Net1()}[kind]
    return Pipeline(Driver(), kind, attention)


def timed(fn, frame: np.ndarray, rounds: int) -> list[float]:
    out = []
    for _ in range(rounds):
        started = time.perf_counter()
        fn(frame)
        out.append(time.perf_counter() - started)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    for name in NAMES:
        ap.add_argument(f"--{name}", help=f"{name} run folder (default: untrained weights)")
    ap.add_argument(
        "--frames",
        help="dataset folder: calibrate int8 on its first training episode, time frames of its "
        "first test episode and compare the action MSE of fp32 and int8 on all test episodes "
        "(default: random frames, which time the same but say nothing about accuracy)",
    )
    ap.add_argument(
        "--repeats", type=int, default=400, help="timed frames per variant (default 400)"
    )
    ap.add_argument("--out", help="also write the report to this file")
    args = ap.parse_args()
    import onnxruntime as ort

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    test_frames = test_actions = None
    if args.frames:
        from gazedrive.data.store import DatasetReader

        reader = DatasetReader(args.frames)
        calibration = reader.load_frames(reader.episode_indices("train")[0])[::10][:64]
        tests = reader.episode_indices("test")
        test_frames = np.concatenate([reader.load_frames(e) for e in tests])
        test_actions = np.concatenate([reader.load_episode(e).actions for e in tests])
        frames = test_frames[::5][:64]
    else:
        frames = rng.integers(0, 256, (64, 96, 96, 3), dtype=np.uint8)
        calibration = rng.integers(0, 256, (64, 96, 96, 3), dtype=np.uint8)
    lines = [
        "# gazedrive inference benchmark (batch 1, one thread)",
        f"command: {' '.join(sys.argv)}",
        f"torch {torch.__version__}, onnxruntime {ort.__version__}, "
        f"capability {torch.backends.cpu.get_cpu_capability()}",
        f"load average at start (other processes share these cores): {os.getloadavg()[0]:.2f}",
        "",
    ]
    print("\n".join(lines), flush=True)
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    with tempfile.TemporaryDirectory() as tmp:
        for name in NAMES:
            pipeline = build(name, getattr(args, name))
            path = Path(tmp) / f"{name}.onnx"
            export_onnx(pipeline, path)
            session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
            reference = pipeline.act(frames)
            onnx_diff = np.abs(session.run(None, {"frames": frames})[0] - reference).max()
            fast = fast_pipeline(pipeline, calibration)
            fast_diff = np.abs(fast.act(frames) - reference)
            variants = {
                "torch fp32": pipeline.act,
                "torch int8 (fast_pipeline)": fast.act,
                "onnxruntime fp32": lambda f, s=session: s.run(None, {"frames": f}),
            }
            times: dict[str, list[float]] = {k: [] for k in variants}
            one = frames[:1]
            for fn in variants.values():  # warm-up
                timed(fn, one, 30)
            for _ in range(10):
                for key, fn in variants.items():
                    times[key] += timed(fn, one, args.repeats // 10)
            block = [f"{name} ({pipeline.kind}):"]
            for key, t in times.items():
                t = sorted(t)
                block.append(
                    f"  {key:34s} median {statistics.median(t) * 1e3:6.3f} ms   "
                    f"p90 {t[int(0.9 * len(t))] * 1e3:6.3f} ms"
                )
            block.append(f"  max |onnx − torch fp32| = {onnx_diff:.2e}")
            block.append(
                f"  |int8 − fp32| actions over {len(frames)} frames: "
                f"max {fast_diff.max():.2e}, mean {fast_diff.mean():.2e}"
            )
            if test_frames is not None:
                fp32_mse = float(((pipeline.act(test_frames) - test_actions) ** 2).mean())
                int8_mse = float(((fast.act(test_frames) - test_actions) ** 2).mean())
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
