"""`torchrun --nproc-per-node 2` data-parallel training on CPU (gloo) through the real CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
import torch

from fixtures.training import REPO, metrics, salmaps_dataset
from gazedrive.train.config import resolve_config
from gazedrive.train.loop import fit

OPTIONS = {"epochs": 2, "batch_size": 32, "seed": 5, "precision": "fp32", "lr": 2e-3}


def torchrun(data: str, out: str, nproc: int = 2) -> tuple[int, str]:
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc-per-node",
        str(nproc),
        "--standalone",
        "-m",
        "gazedrive.cli.train",
        "driver",
        "--data",
        data,
        "--out",
        out,
        "--no-progress",
        *[f"--{k.replace('_', '-')}={v}" for k, v in OPTIONS.items()],
    ]
    # Own session, so a hang kills torchrun's workers too, not only the launcher.
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        output, _ = proc.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        output, _ = proc.communicate()
        raise AssertionError(f"torchrun did not finish in 180 s:\n{output[-3000:]}") from None
    return proc.returncode, output


@pytest.mark.slow  # long end-to-end work (the default suite's 10 minutes)
def test_two_process_training_matches_one_process(tiny_dataset, tmp_path_factory, tmp_path):
    data = str(salmaps_dataset(tiny_dataset, tmp_path_factory))
    returncode, output = torchrun(data, str(tmp_path / "ddp"))
    assert returncode == 0, output[-3000:]
    config = json.loads((tmp_path / "ddp" / "config.json").read_text())
    assert config["world_size"] == 2 and config["threads"] == 1  # torchrun sets OMP_NUM_THREADS=1

    threads = torch.get_num_threads()
    try:  # the same run in one process (and one thread, like each torchrun rank)
        single = fit(
            resolve_config("driver", data, threads=1, **OPTIONS), tmp_path / "one", progress=False
        )
    finally:
        torch.set_num_threads(threads)
    ddp = metrics(tmp_path / "ddp")
    assert ddp[0]["val_loss"] == pytest.approx(
        single[0]["val_loss"], rel=1e-6
    )  # same initial weights
    # Each rank computes half of every batch; the all-reduced gradient is the full-batch one,
    # so the runs differ only by float summation order.
    for a, b in zip(ddp[1:], single[1:], strict=True):
        assert a["val_loss"] == pytest.approx(b["val_loss"], rel=0.02)
        assert a["train_loss"] == pytest.approx(b["train_loss"], rel=0.02)
    assert ddp[-1]["val_loss"] < 0.8 * ddp[0]["val_loss"]
    # Only rank 0 wrote: one metrics file with one line per epoch.
    assert (
        len((tmp_path / "ddp" / "metrics.jsonl").read_text().splitlines()) == OPTIONS["epochs"] + 1
    )
