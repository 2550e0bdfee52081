"""Frames per second of sync + saliency maps: vectorised stage vs a per-frame Python loop.

Both compute the same thing from the same synthetic 60 Hz stream (with blinks and outliers)
for 50 fps frames: sync (reference + 4 previous samples, outlier radius, decaying weights)
and eq. 1 maps stored as float16, plus the central-bias crops. The baseline is what one
would write first: a Python loop over frames, bisect for the reference, a loop over the
window, and a numpy map per frame. Results are checked equal before timing is reported.

    python benchmarks/gaze.py [--frames 3000] [--repeat 3] [--out /work/notes/gaze_benchmark.txt]
"""

from __future__ import annotations

import argparse
import bisect
import io
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from gazedrive.gaze.maps.central_bias import (
    central_bias_crops,
    central_mask,
    corner_boxes,
    crop_resize,
    transform_points,
)
from gazedrive.gaze.maps.saliency import SaliencyConfig, gaussian_maps
from gazedrive.gaze.sync.config import SyncConfig
from gazedrive.gaze.sync.points import sync_points
from gazedrive.io import atomic_write

H = W = 96


def make_inputs(n_frames: int, seed: int = 0):
    """Frames at 50 fps and a 60 Hz stream shaped like driver gaze: ~280 ms fixations at
    random points of the picture above the car, 0.2-px noise, 3 % outliers, 4 % invalid."""
    rng = np.random.default_rng(seed)
    frame_t = np.arange(n_frames) / 50.0
    t = np.arange(-0.2, frame_t[-1] + 0.2, 1 / 60)
    t = np.sort(t + rng.normal(0, 5e-4, len(t)))  # 60 Hz with jitter
    fixation = np.cumsum(rng.random(len(t)) < (1 / 60) / 0.28)  # a new fixation every ~280 ms
    centres = np.column_stack(
        [rng.uniform(8, 88, fixation[-1] + 1), rng.uniform(8, 72, fixation[-1] + 1)]
    )
    xy = centres[fixation] + rng.normal(0, 0.2 * 5.1, (len(t), 2))
    outlier = rng.random(len(t)) < 0.03
    xy[outlier] += rng.normal(0, 20, (outlier.sum(), 2))
    valid = rng.random(len(t)) > 0.04
    frames = rng.integers(0, 255, (n_frames, H, W, 3), dtype=np.uint8)
    return frame_t, t, xy[:, 0], xy[:, 1], valid, frames


def vec_sync_maps(frame_t, t, x, y, valid, sync: SyncConfig, sigma: float):
    usable = valid & (x >= 0) & (x < W) & (y >= 0) & (y < H)
    points = sync_points(t, x, y, usable, frame_t, sync, W)
    gaze = points[["x", "y"]].to_numpy(np.float32)
    ok = points["valid"].to_numpy()
    return gaze, ok, gaussian_maps(gaze, H, W, sigma, ok)


def vec_crops(frames, gaze, ok, sigma: float):
    aug = central_bias_crops(frames, gaze, ok, sigma)
    return aug["aug_frames"], gaussian_maps(aug["aug_gaze"], H, W, sigma)


def loop_sync_maps(frame_t, t, x, y, valid, sync: SyncConfig, sigma: float, dtype=np.float16):
    radius = sync.outlier_radius_frac * W
    usable = [bool(v) and 0 <= a < W and 0 <= b < H for v, a, b in zip(valid, x, y, strict=True)]
    good_t = [float(t[i]) for i in range(len(t)) if usable[i]]
    good_i = [i for i in range(len(t)) if usable[i]]
    cols, rows = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    gaze = np.full((len(frame_t), 2), np.nan, np.float32)
    ok = np.zeros(len(frame_t), bool)
    maps = np.zeros((len(frame_t), H, W), dtype)
    for f, ft in enumerate(frame_t):
        k = bisect.bisect_right(good_t, ft) - 1
        if k < 0 or ft - good_t[k] > sync.max_age_s:
            continue
        ref = good_i[k]
        sx = sy = sw = 0.0
        for back in range(sync.window):
            i = ref - back
            if i < 0 or not usable[i] or math.hypot(x[i] - x[ref], y[i] - y[ref]) > radius:
                continue
            w = sync.weight_decay**back
            sx, sy, sw = sx + w * x[i], sy + w * y[i], sw + w
        gaze[f] = sx / sw, sy / sw
        ok[f] = True
        maps[f] = np.exp(-((cols - gaze[f, 0]) ** 2 + (rows - gaze[f, 1]) ** 2) / (2 * sigma**2))
    return gaze, ok, maps


def loop_crops(frames, gaze, ok, sigma: float):
    cols, rows = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    boxes = corner_boxes(W, H, sigma)
    aug_frames, aug_maps = [], []
    for f in range(len(frames)):
        if not (ok[f] and central_mask(gaze[f : f + 1], W, H, sigma)[0]):
            continue
        for box in boxes:
            aug_frames.append(crop_resize(frames[f : f + 1], box)[0])
            g = transform_points(gaze[f], box, W, H)
            aug_maps.append(np.exp(-((cols - g[0]) ** 2 + (rows - g[1]) ** 2) / (2 * sigma**2)))
    return np.array(aug_frames).reshape(-1, H, W, 3), np.array(aug_maps, np.float16).reshape(
        -1, H, W
    )


def interleaved(contenders: dict, repeat: int) -> dict[str, tuple[float, tuple]]:
    """Best time of each contender over ``repeat`` rounds, the contenders taking turns in
    every round (after one untimed warm-up round), so machine load and allocator state
    fall on all of them alike."""
    best = {name: math.inf for name in contenders}
    out: dict[str, tuple] = {}
    for round_ in range(repeat + 1):
        for name, (fn, args) in contenders.items():
            out[name] = None
            start = time.perf_counter()
            out[name] = fn(*args)
            if round_:
                best[name] = min(best[name], time.perf_counter() - start)
    return {name: (best[name], out[name]) for name in contenders}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="/work/notes/gaze_benchmark.txt")
    args = ap.parse_args()
    sync, sigma = SyncConfig(), SaliencyConfig().sigma(W)
    frame_t, t, x, y, valid, frames = make_inputs(args.frames)
    gaussian_maps(np.zeros((1, 2)), H, W, sigma)  # warm-up: imports torch's converter once
    stream = (frame_t, t, x, y, valid, sync, sigma)
    first = interleaved(
        {
            "vec": (vec_sync_maps, stream),
            "loop": (loop_sync_maps, stream),
            "loop32": (loop_sync_maps, (*stream, np.float32)),
        },
        args.repeat,
    )
    (vec_s, (gaze, ok, maps)), (loop_s, (gaze2, ok2, maps2)) = first["vec"], first["loop"]
    crop_args = (frames, gaze, ok, sigma)
    second = interleaved(
        {"vec": (vec_crops, crop_args), "loop": (loop_crops, crop_args)}, args.repeat
    )
    (crop_s, (aug, aug_maps)), (crop_loop_s, (aug2, aug_maps2)) = second["vec"], second["loop"]
    # Same answers, or the timing means nothing.
    np.testing.assert_array_equal(ok, ok2)
    np.testing.assert_allclose(gaze[ok], gaze2[ok], atol=1e-4)
    np.testing.assert_allclose(maps.astype(np.float32), maps2.astype(np.float32), atol=2e-3)
    np.testing.assert_array_equal(aug, aug2)
    np.testing.assert_allclose(aug_maps.astype(np.float32), aug_maps2.astype(np.float32), atol=2e-3)
    n = args.frames
    buffer = io.BytesIO()
    start = time.perf_counter()
    np.savez_compressed(buffer, maps=maps, gaze=gaze, valid=ok)
    write_s = time.perf_counter() - start

    def row(name: str, loop: float, vec: float) -> str:
        return (
            f"{name:<28} loop {n / loop:9.0f} frames/s   vectorised {n / vec:9.0f} frames/s"
            f"   ratio {loop / vec:5.1f}x"
        )

    lines = [
        "gazedrive benchmark: gaze sync + saliency maps, frames per second (single process)",
        f"command: python {' '.join(sys.argv)}",
        f"machine: {platform.machine()}, {os.cpu_count()} cores visible (shared), "
        f"Python {platform.python_version()}, numpy {np.__version__}",
        f"input: {n} frames at 50 fps, {len(t)} gaze samples at 60 Hz, {int(ok.sum())} frames "
        f"with gaze, {int(len(aug) / 4)} with central gaze ({len(aug)} crops); best of {args.repeat} interleaved rounds after a warm-up round",
        row("sync + maps (eq. 1)", loop_s, vec_s) + "   (target >= 20x)",
        row("  same, loop storing float32", first["loop32"][0], vec_s) + "   (not the format)",
        row("central-bias crops", crop_loop_s, crop_s),
        row("all of salmaps' compute", loop_s + crop_loop_s, vec_s + crop_s),
        f"(for scale: writing the maps as compressed npz, as salmaps does: {n / write_s:.0f} "
        f"frames/s, {len(buffer.getvalue()) / n / 1e3:.1f} kB per frame)",
        "notes: the loop is a Python loop over frames (bisect for the reference, a loop over",
        "the window, one numpy eq. 1 map per frame stored into float16). Most of its map time",
        "is numpy's float16 cast, which takes a slow path for subnormal halves (the Gaussian",
        "tails); the vectorised stage converts the same values bit for bit with torch's",
        "converter. Crops are image resampling, already numpy per call in both, so batching",
        "gains little there. File writing is not in the timed rows.",
    ]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        atomic_write(Path(args.out), lambda p: p.write_text(text))


if __name__ == "__main__":
    main()
