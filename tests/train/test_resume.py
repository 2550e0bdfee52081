"""SIGKILL a real `gazedrive train` process, `--resume` it: the result equals an uninterrupted run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from safetensors.torch import load_file

from fixtures.training import REPO, cli, metrics, salmaps_dataset

# One thread each: the two runs share the 2 cores without oversubscribing OpenMP.
ARGS = [
    "--epochs",
    "3",
    "--batch-size",
    "16",
    "--seed",
    "3",
    "--precision",
    "bf16",
    "--threads",
    "1",
    "--no-progress",
]


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "gazedrive.cli.train", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.slow  # long end-to-end work (the default suite's 10 minutes)
def test_sigkill_then_resume_gives_the_uninterrupted_weights(
    tiny_dataset, tmp_path_factory, tmp_path
):
    data = str(salmaps_dataset(tiny_dataset, tmp_path_factory))
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    # Both runs at once: the uninterrupted reference and the one we kill mid-training.
    reference = start("driver", "--data", data, "--out", str(whole), *ARGS)
    victim = start("driver", "--data", data, "--out", str(killed), *ARGS)
    marker = killed / "checkpoint" / "epoch_0001.json"
    deadline = time.monotonic() + 120
    while not marker.exists():
        assert victim.poll() is None, victim.communicate()
        assert time.monotonic() < deadline, "no checkpoint after 120 s"
        time.sleep(0.02)
    time.sleep(0.2)  # into epoch 2
    assert victim.poll() is None, "the run finished before it could be killed"
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    assert victim.returncode == -signal.SIGKILL
    done = [r["epoch"] for r in metrics(killed)]
    assert 1 <= done[-1] < 3

    cli(
        "driver", "--out", str(killed), "--resume", "--no-progress"
    )  # options come from config.json
    _, err = reference.communicate(timeout=300)
    assert reference.returncode == 0, err

    for name in ("weights.safetensors", "checkpoint/epoch_0003.safetensors"):
        a, b = load_file(str(whole / name)), load_file(str(killed / name))
        assert a.keys() == b.keys()
        for key in a:
            assert a[key].equal(b[key]), f"{name}: {key} differs"
    assert metrics(whole) == [
        {**r, "train_seconds": w["train_seconds"], "images_per_s": w["images_per_s"]}
        if "train_seconds" in r
        else r
        for r, w in zip(metrics(killed), metrics(whole), strict=True)
    ]
